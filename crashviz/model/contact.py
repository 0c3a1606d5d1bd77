"""The geometric rule: point of impact (POI) and contact plane from two overlapping outlines.

Paper sections "Definition of the point of impact by geometrical rules" and "Definition of the
contact plane by geometrical rules":

1. each vehicle is the outline rectangle of paper Fig. 2 (:func:`crashviz.model.vehicle.outline_world`);
2. after first contact both vehicles move on for a penetration time (the paper uses 30 ms,
   :data:`PENETRATION_TIME`, :func:`advance_pose`) so that the outlines overlap;
3. the overlap polygon is found by Sutherland-Hodgman clipping (paper ref. [11]);
4. the POI is the centroid of the overlap, paper eqs (26)-(28);
5. the contact plane is the line through the points where the two outline boundaries cross
   (exact for two points, total least squares for more), moved parallel through the POI.

All lengths are metres, areas m^2, angles radians in the ground frame (counter-clockwise from +x).
The contact-plane angle is the direction of the tangent t, normalised to (-pi/2, pi/2]; the
impact model does not depend on t versus -t.

Static obstacles (library buildings are convex 12-gons, parked vehicles quadrilaterals) use the
same rule: every kernel takes convex polygons (n, 2) with any n >= 3 vertices, the counts coming
from the array shapes. :func:`geometric_contact` and :func:`outlines_overlap` accept them from
Python; :func:`contact_convex` and :func:`overlap_convex` are the ``@njit`` entry points for other
numba code (a post-crash run-out), :func:`contact_convex_into` and :func:`overlap_convex_into` the
same with caller-held work arrays. The batch API stays quadrilateral-only. For two quadrilaterals
every path gives bit-identical results (same floating-point operations in the same order).

Obstacles need not be convex (an L-shaped building): :func:`contact_polygon` and
:func:`overlap_polygon` take a convex vehicle outline and any simple polygon. A convex polygon
goes through the convex functions (bit-identical); otherwise the obstacle is clipped by the
vehicle (Sutherland-Hodgman clips any subject by a convex clip polygon) and touching is decided
by edge proximity (see docs/contact.md).

Degenerate configurations (documented in ``docs/contact.md`` and tested in
``tests/test_contact.py``) are resolved by the first rule of this list that applies; the rule used
is reported as ``case``:

``"none"``
    The outlines do not touch: ``contact`` is False, no POI, no plane (``None`` in the scalar API,
    zeros with ``contact == False`` in the batch API; never NaN).
``"crossings"``
    Two or more distinct crossing points whose scatter has a direction: the line through them
    (principal axis = orthogonal least squares, which unlike y-on-x regression does not depend on
    the orientation of the scene). A stretch where the two boundaries run together (collinear,
    overlapping edges, e.g. an aligned rear-end impact) counts as one crossing point at the middle
    of that stretch, because the boundaries separate somewhere along it and the middle is the
    unbiased choice.
``"shared_edge"``
    Fewer than two crossing points but the boundaries share a straight stretch (edges touching
    with zero overlap area, a small outline lying against the side of a larger one, identical
    outlines): the tangent runs along the longest shared stretch.
``"single_crossing"``
    One crossing point lying inside an edge of one outline (a corner touching a side from outside
    with zero area, or from inside when one outline contains the other): the struck side.
``"contained"``
    One outline lies inside the other without touching its boundary: the side of the outer
    (struck) outline nearest to the POI, the side through which the inner one came in. When two
    non-parallel sides are equally near, this rule (like ``"shared_edge"`` with two equally long
    non-parallel stretches) declines and the next one decides, because any pick would depend on
    the orientation of the scene.
``"overlap_axis"``
    No rule above applies (e.g. the crossing points form a square): the principal axis of the
    overlap polygon, i.e. the direction along which the overlap is longest.
``"centre_line"``
    Still undefined (isotropic overlap, corner-to-corner touching): the tangent is perpendicular
    to the line joining the two outline centres, as for two touching discs.
``"outline1_axis"``
    The centres coincide as well (concentric squares): vehicle 1's lateral axis (its front edge).
    This last resort is the only rule that is not symmetric under swapping the outlines.

When the overlap area is zero (the outlines only touch) the POI is the centre of the contact set:
the midpoint of the touching segment, or the touching point. ``overlap_area`` is then 0.

Geometric tolerance: ``1e-9`` times the longest outline edge (about 5 nm for a car). Vertices
closer than that are merged, points that close to a boundary are on it, outlines that close are
touching, and an overlap thinner than that (area / perimeter) has zero area. The overlap polygon
itself comes from an exact clip, so the tolerance never enlarges its area.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from crashviz.core.params import PENETRATION_TIME

# The penetration time [s] between first contact and the collision configuration (paper: 30 ms)
# is declared once, in crashviz.core.params.

MAX_VERTICES = 8
"""The overlap of two convex quadrilaterals has at most 8 vertices (and the boundaries at most 8
crossing points); in general the overlap of convex polygons with nA and nB vertices has at most
nA + nB (:func:`max_vertices`)."""

REL_TOL = 1e-9
"""Geometric tolerance relative to the longest outline edge (see module docstring)."""

CASE_NAMES = (
    "none",
    "crossings",
    "shared_edge",
    "single_crossing",
    "contained",
    "overlap_axis",
    "centre_line",
    "outline1_axis",
)
"""Names of the plane rules; ``ContactBatch.case`` holds indices into this tuple."""

_NONE, _CROSSINGS, _SHARED, _SINGLE, _CONTAINED, _OVERLAP_AXIS, _CENTRE_LINE, _OUTLINE1 = range(8)

# Clipping a convex n-gon by a half-plane yields at most n + 1 vertices; even in floating-point
# degenerate cases every input vertex emits at most two, so for two quadrilaterals
# 4 -> 8 -> 16 -> 32 -> 64 bounds it. For other polygons that doubling bound (nA * 2**nB) is too
# large to allocate; the clip buffers then hold _buf_size(nA, nB) rows and _clip guards its
# writes (exact clipping never produces more than nA + nB vertices, so the guard can only drop
# rounding duplicates, never happens for quadrilaterals, and never writes out of bounds).
_BUF = 64
_ISOTROPY = 1e-6  # relative eigenvalue gap below which a scatter has no direction


@njit(cache=True)
def max_vertices(n_a: int, n_b: int) -> int:
    """Most vertices of the overlap of convex polygons with n_a and n_b vertices (8 for quads)."""
    return n_a + n_b


@njit(cache=True)
def _buf_size(n_a, n_b):
    """Rows of the clip/work buffers: _BUF (exact bound) for quadrilaterals, else bounded."""
    return max(_BUF, 8 * (n_a + n_b))


# --------------------------------------------------------------------------------------------
# numba kernels
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _seg_dist(px, py, ax, ay, bx, by):
    """Distance [m] from point p to segment ab."""
    dx = bx - ax
    dy = by - ay
    l2 = dx * dx + dy * dy
    t = 0.0
    if l2 > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / l2
        if t < 0.0:
            t = 0.0
        elif t > 1.0:
            t = 1.0
    ex = ax + t * dx - px
    ey = ay + t * dy - py
    return math.sqrt(ex * ex + ey * ey)


@njit(cache=True)
def _boundary_dist_n(px, py, Q, n):
    m = np.inf
    for k in range(n):
        j = (k + 1) % n
        d = _seg_dist(px, py, Q[k, 0], Q[k, 1], Q[j, 0], Q[j, 1])
        if d < m:
            m = d
    return m


@njit(cache=True)
def _boundary_dist(px, py, Q):
    """Distance [m] from a point to the boundary of convex polygon Q (n, 2)."""
    if Q.shape[0] == 4:
        return _boundary_dist_n(px, py, Q, 4)
    return _boundary_dist_n(px, py, Q, Q.shape[0])


@njit(cache=True)
def _edge_interior(px, py, Q, tol, out):
    """If p lies inside an edge of Q (on it, away from both corners), write its direction into
    ``out`` and return True."""
    n = Q.shape[0]
    for k in range(n):
        j = k + 1 if k + 1 < n else 0
        if _seg_dist(px, py, Q[k, 0], Q[k, 1], Q[j, 0], Q[j, 1]) <= tol:
            dk = math.hypot(px - Q[k, 0], py - Q[k, 1])
            dj = math.hypot(px - Q[j, 0], py - Q[j, 1])
            if dk > tol and dj > tol:
                out[0] = Q[j, 0] - Q[k, 0]
                out[1] = Q[j, 1] - Q[k, 1]
                return True
    return False


@njit(cache=True)
def _inside_all(P, Q, tol):
    """True when every corner of P lies inside or within tol of convex CCW polygon Q."""
    nq = Q.shape[0]
    npt = P.shape[0]
    for k in range(nq):
        j = k + 1 if k + 1 < nq else 0
        ex = Q[j, 0] - Q[k, 0]
        ey = Q[j, 1] - Q[k, 1]
        L = math.hypot(ex, ey)
        for i in range(npt):
            d = (ex * (P[i, 1] - Q[k, 1]) - ey * (P[i, 0] - Q[k, 0])) / L
            if d < -tol:
                return False
    return True


@njit(cache=True)
def _parallel(ax, ay, bx, by):
    """True when two directions are parallel or antiparallel (to 1e-9 rad)."""
    return abs(ax * by - ay * bx) <= 1e-9 * math.hypot(ax, ay) * math.hypot(bx, by)


@njit(cache=True)
def _nearest_edge(px, py, Q, tol, out, segments=False):
    """Direction of the edge of Q whose line is nearest to p (p inside Q).

    For a convex Q the nearest line is the nearest side; for a non-convex Q pass
    ``segments=True``: the distances are then to the edges themselves (a notch edge's line can
    pass near p far from the edge). Returns False when a non-parallel edge is as near (within
    tol): the nearest side is then ambiguous, and picking one would make the result depend on the
    orientation of the scene.
    """
    n = Q.shape[0]
    dist = np.empty(n)
    for k in range(n):
        j = (k + 1) % n
        if segments:
            dist[k] = _seg_dist(px, py, Q[k, 0], Q[k, 1], Q[j, 0], Q[j, 1])
            continue
        ex = Q[j, 0] - Q[k, 0]
        ey = Q[j, 1] - Q[k, 1]
        dist[k] = abs(ex * (py - Q[k, 1]) - ey * (px - Q[k, 0])) / math.hypot(ex, ey)
    kb = int(np.argmin(dist))
    bx = Q[(kb + 1) % n, 0] - Q[kb, 0]
    by = Q[(kb + 1) % n, 1] - Q[kb, 1]
    for k in range(n):
        if k != kb and dist[k] <= dist[kb] + tol:
            if not _parallel(Q[(k + 1) % n, 0] - Q[k, 0], Q[(k + 1) % n, 1] - Q[k, 1], bx, by):
                return False
    out[0] = bx
    out[1] = by
    return True


@njit(cache=True)
def _load_ccw(src, dst, rx, ry, n):
    """Copy a simple polygon src (n, 2) into dst (n, 2) relative to (rx, ry), counter-clockwise
    (the sign of the shoelace sum is the orbit direction of any simple polygon)."""
    s = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        s += src[i, 0] * src[j, 1] - src[j, 0] * src[i, 1]
    for i in range(n):
        k = i if s >= 0.0 else n - 1 - i
        dst[i, 0] = src[k, 0] - rx
        dst[i, 1] = src[k, 1] - ry


@njit(cache=True)
def _clip(A, B, tol, buf1, buf2):
    """Sutherland-Hodgman: clip CCW A by each edge of convex CCW B.

    A may be any simple polygon (:func:`contact_polygon` clips a non-convex obstacle by the
    vehicle): the result then may contain zero-width bridges along B's edges where the overlap
    falls apart in pieces; they add nothing to its area or first moments.

    A vertex within ``tol`` outside an edge counts as inside, so touching outlines give a
    degenerate (zero-area) polygon instead of nothing. Returns (vertex count, buffer holding them).
    Every input vertex emits at most two, so a pass whose input has more than half the buffer's
    rows first drops its trailing vertices (see _BUF): nothing is written out of bounds. For two
    quadrilaterals with buffers of _BUF rows that cannot happen.
    """
    na = A.shape[0]
    nb = B.shape[0]
    cap = min(buf1.shape[0], buf2.shape[0])
    src = buf1
    dst = buf2
    for i in range(na):
        src[i, 0] = A[i, 0]
        src[i, 1] = A[i, 1]
    n = na
    for k in range(nb):
        j = k + 1 if k + 1 < nb else 0
        x0 = B[k, 0]
        y0 = B[k, 1]
        ex = B[j, 0] - x0
        ey = B[j, 1] - y0
        L = math.hypot(ex, ey)
        if 2 * n > cap:
            n = cap // 2
        m = 0
        px = src[n - 1, 0]
        py = src[n - 1, 1]
        dp = (ex * (py - y0) - ey * (px - x0)) / L
        for i in range(n):
            cx = src[i, 0]
            cy = src[i, 1]
            dc = (ex * (cy - y0) - ey * (cx - x0)) / L
            cin = dc >= -tol
            pin = dp >= -tol
            if cin != pin:
                t = dp / (dp - dc)
                if t < 0.0:
                    t = 0.0
                elif t > 1.0:
                    t = 1.0
                dst[m, 0] = px + t * (cx - px)
                dst[m, 1] = py + t * (cy - py)
                m += 1
            if cin:
                dst[m, 0] = cx
                dst[m, 1] = cy
                m += 1
            px = cx
            py = cy
            dp = dc
        tmp = src
        src = dst
        dst = tmp
        n = m
        if n == 0:
            break
    return n, src


@njit(cache=True)
def _dedupe(P, n, out, tol):
    """Copy P[:n] into out without consecutive (cyclic) vertices closer than tol; return count."""
    k = 0
    for i in range(n):
        if k == 0 or math.hypot(P[i, 0] - out[k - 1, 0], P[i, 1] - out[k - 1, 1]) > tol:
            out[k, 0] = P[i, 0]
            out[k, 1] = P[i, 1]
            k += 1
    while k > 1 and math.hypot(out[k - 1, 0] - out[0, 0], out[k - 1, 1] - out[0, 1]) <= tol:
        k -= 1
    return k


@njit(cache=True)
def _area_centroid(P, n):
    """Signed area [m^2] and centroid of polygon P[:n], paper eqs (26)-(28).

    Summed relative to the first vertex so that a small overlap far from the origin keeps its
    precision (the formulas are translation invariant).
    """
    ox = P[0, 0]
    oy = P[0, 1]
    a = 0.0
    cx = 0.0
    cy = 0.0
    for i in range(n):
        j = (i + 1) % n
        xi = P[i, 0] - ox
        yi = P[i, 1] - oy
        xj = P[j, 0] - ox
        yj = P[j, 1] - oy
        cr = xi * yj - xj * yi
        a += cr
        cx += (xi + xj) * cr
        cy += (yi + yj) * cr
    a *= 0.5
    if a != 0.0:
        cx = cx / (6.0 * a) + ox
        cy = cy / (6.0 * a) + oy
    else:
        cx = ox
        cy = oy
    return a, cx, cy


@njit(cache=True)
def _polygon_axis(P, n, cx, cy, out):
    """Principal axis (largest second moment) of polygon P[:n] about (cx, cy); False if isotropic."""
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for i in range(n):
        j = (i + 1) % n
        xi = P[i, 0] - cx
        yi = P[i, 1] - cy
        xj = P[j, 0] - cx
        yj = P[j, 1] - cy
        cr = xi * yj - xj * yi
        sxx += cr * (xi * xi + xi * xj + xj * xj)
        syy += cr * (yi * yi + yi * yj + yj * yj)
        sxy += cr * (xi * yj + 2.0 * xi * yi + 2.0 * xj * yj + xj * yi)
    sxx /= 12.0
    syy /= 12.0
    sxy /= 24.0
    return _axis_from_moments(sxx, syy, sxy, out)


@njit(cache=True)
def _axis_from_moments(sxx, syy, sxy, out):
    tr = sxx + syy
    gap = math.sqrt((sxx - syy) ** 2 + 4.0 * sxy * sxy)
    if tr <= 0.0 or gap <= _ISOTROPY * tr:
        return False
    th = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    out[0] = math.cos(th)
    out[1] = math.sin(th)
    return True


@njit(cache=True)
def _normalise_angle(dx, dy):
    """Angle of direction (dx, dy) in (-pi/2, pi/2]."""
    th = math.atan2(dy, dx)
    if th > 0.5 * math.pi:
        th -= math.pi
    elif th <= -0.5 * math.pi:
        th += math.pi
    return th


@njit(cache=True)
def _vertex_mean(P):
    """Mean of the vertices of P (n, 2): summed in order, times 1/n (for n = 4 this is exactly
    0.25 * (p0 + p1 + p2 + p3), as 1/4 is exact)."""
    n = P.shape[0]
    sx = P[0, 0]
    sy = P[0, 1]
    for i in range(1, n):
        sx += P[i, 0]
        sy += P[i, 1]
    w = 1.0 / n
    return w * sx, w * sy


@njit(cache=True)
def _reference(o1, o2, n1, n2):
    """Mean of all vertices of both outlines, symmetric in the two (bit for bit: the sums pair
    o1[i] + o2[i], then the rest of the longer one). For two quadrilaterals 1/8 is exact."""
    m = min(n1, n2)
    rx = 0.0
    ry = 0.0
    for i in range(m):
        rx += o1[i, 0] + o2[i, 0]
        ry += o1[i, 1] + o2[i, 1]
    for i in range(m, n1):
        rx += o1[i, 0]
        ry += o1[i, 1]
    for i in range(m, n2):
        rx += o2[i, 0]
        ry += o2[i, 1]
    w = 1.0 / (n1 + n2)
    return rx * w, ry * w


@njit(cache=True)
def _longest_edge(A, B, na, nb):
    """Longest edge of either polygon (max is exact, so the order of the edges does not matter)."""
    s = 0.0
    i = na - 1
    for j in range(na):
        s = max(s, math.hypot(A[j, 0] - A[i, 0], A[j, 1] - A[i, 1]))
        i = j
    i = nb - 1
    for j in range(nb):
        s = max(s, math.hypot(B[j, 0] - B[i, 0], B[j, 1] - B[i, 1]))
        i = j
    return s


@njit(cache=True)
def _prepare_n(o1, o2, A, B, na, nb):
    rx, ry = _reference(o1, o2, na, nb)
    _load_ccw(o1, A, rx, ry, na)
    _load_ccw(o2, B, rx, ry, nb)
    return rx, ry, REL_TOL * _longest_edge(A, B, na, nb)


@njit(cache=True)
def _prepare(o1, o2, A, B):
    """Load o1, o2 (nA, 2), (nB, 2) counter-clockwise into A, B relative to the reference point
    (rx, ry) of :func:`_reference`; return (rx, ry, tol) with tol = REL_TOL * longest edge."""
    if A.shape[0] == 4 and B.shape[0] == 4:
        # constant vertex counts let the compiler unroll the loops as in quadrilateral-only code
        return _prepare_n(o1, o2, A, B, 4, 4)
    return _prepare_n(o1, o2, A, B, A.shape[0], B.shape[0])


@njit(cache=True)
def _fallback_centres(A, B, tol, d):
    """Rules centre_line / outline1_axis; returns the case index and writes the direction."""
    ax, ay = _vertex_mean(A)
    bx, by = _vertex_mean(B)
    if math.hypot(bx - ax, by - ay) > tol:
        d[0] = -(by - ay)
        d[1] = bx - ax
        return _CENTRE_LINE
    # outline_world order: front-right, front-left: the front edge, vehicle 1's lateral axis
    d[0] = A[1, 0] - A[0, 0]
    d[1] = A[1, 1] - A[0, 1]
    return _OUTLINE1


@njit(cache=True)
def _contact_pair(
    o1, o2, A, B, buf1, buf2, clean, pts, runs, flags, d, poly_out, cross_out, fout, iout, general
):
    """The geometric rule for one pair of convex outlines o1 (nA, 2), o2 (nB, 2); see the module
    docstring.

    ``general``: o2 may be any simple polygon (o1 stays convex). The overlap is then o2 clipped
    by o1 (instead of o1 by o2), its vertex count is not capped at nA + nB (poly_out and
    cross_out need the work buffers' rows), and the "contained" rule asks whether o1 lies inside
    o2 by area and takes o2's nearest edge, not edge line. With ``general`` False the arithmetic
    is the convex rule's, operation for operation.

    A (nA, 2) and B (nB, 2) are work arrays for the CCW copies; buf1, buf2, clean, pts (R, 2),
    runs (R, 3) and flags (R, 2) are work buffers with R >= _buf_size(nA, nB) rows (exactly _BUF
    for quadrilaterals). Writes poly_out and cross_out (at least nA + nB rows each),
    fout = [poi_x, poi_y, angle, area] and iout = [contact, case, n_poly, n_cross].
    """
    for i in range(4):
        fout[i] = 0.0
        iout[i] = 0
    # Work relative to a point symmetric in the two outlines: precision does not depend on where
    # the scene is, and swapping the outlines does not change the reference.
    rx, ry, tol = _prepare(o1, o2, A, B)
    maxv = clean.shape[0] if general else A.shape[0] + B.shape[0]
    # the clip polygon must be convex: o1 (a vehicle) in the general case
    S = B if general else A
    C = A if general else B

    # The overlap comes from exact clipping (inside means not outside at all), so the tolerance
    # never enlarges it; only when that leaves no area does the tolerant clip decide whether the
    # outlines touch and where.
    n, P = _clip(S, C, 0.0, buf1, buf2)
    k = _dedupe(P, n, clean, tol)
    area = 0.0
    cx = 0.0
    cy = 0.0
    if n >= 3:
        area, cx, cy = _area_centroid(P, n)
    perim = 0.0
    for i in range(k):
        j = (i + 1) % k
        perim += math.hypot(clean[j, 0] - clean[i, 0], clean[j, 1] - clean[i, 1])
    degenerate = k < 3 or area <= tol * perim
    if degenerate:
        if general and not _touching(A, B, tol):
            # clipping a non-convex polygon leaves bridges along A's edges even when nothing
            # overlaps: whether they touch is the edge test's (overlap_polygon's) answer
            return
        n, P = _clip(S, C, tol, buf1, buf2)
        if n == 0:
            return
        k = _dedupe(P, n, clean, tol)
        if general:
            # the contact set: the clipped vertices on B's boundary (bridge vertices are not)
            kk = 0
            for i in range(k):
                if _boundary_dist(clean[i, 0], clean[i, 1], B) <= tol:
                    clean[kk, 0] = clean[i, 0]
                    clean[kk, 1] = clean[i, 1]
                    kk += 1
            k = kk
            if k == 0:
                return
    iout[0] = 1

    if degenerate:
        # Touching only: the contact set is a segment or a point. Its extreme points are the
        # farthest pair of the degenerate polygon's vertices.
        bi = 0
        bj = 0
        best = -1.0
        for i in range(k):
            for j in range(i, k):
                dd = math.hypot(clean[j, 0] - clean[i, 0], clean[j, 1] - clean[i, 1])
                if dd > best:
                    best = dd
                    bi = i
                    bj = j
        px = clean[bi, 0]
        py = clean[bi, 1]
        qx = clean[bj, 0]
        qy = clean[bj, 1]
        if best > tol:
            fout[0] = 0.5 * (px + qx)
            fout[1] = 0.5 * (py + qy)
            d[0] = qx - px
            d[1] = qy - py
            case = _SHARED
            poly_out[0, 0] = px
            poly_out[0, 1] = py
            poly_out[1, 0] = qx
            poly_out[1, 1] = qy
            npoly = 2
        else:
            fout[0] = px
            fout[1] = py
            if _edge_interior(px, py, A, tol, d) or _edge_interior(px, py, B, tol, d):
                case = _SINGLE
            else:
                case = _fallback_centres(A, B, tol, d)
            poly_out[0, 0] = px
            poly_out[0, 1] = py
            npoly = 1
        for i in range(npoly):
            cross_out[i, 0] = poly_out[i, 0] + rx
            cross_out[i, 1] = poly_out[i, 1] + ry
            poly_out[i, 0] += rx
            poly_out[i, 1] += ry
        fout[0] += rx
        fout[1] += ry
        fout[2] = _normalise_angle(d[0], d[1])
        iout[1] = case
        iout[2] = npoly
        iout[3] = npoly
        return

    # A valid convex overlap has at most nA + nB vertices (8 for quadrilaterals); near-degenerate
    # rounding could add collinear extras, which are dropped (smallest triangle first) without
    # changing the shape.
    while k > maxv:
        bi = 0
        best = np.inf
        for i in range(k):
            h = (i - 1) % k
            j = (i + 1) % k
            tri = abs(
                (clean[i, 0] - clean[h, 0]) * (clean[j, 1] - clean[h, 1])
                - (clean[j, 0] - clean[h, 0]) * (clean[i, 1] - clean[h, 1])
            )
            if tri < best:
                best = tri
                bi = i
        for i in range(bi, k - 1):
            clean[i, 0] = clean[i + 1, 0]
            clean[i, 1] = clean[i + 1, 1]
        k -= 1

    # flags[i, 0]: vertex i on both boundaries; flags[i, 1]: edge i -> i+1 lies on both.
    for i in range(k):
        x = clean[i, 0]
        y = clean[i, 1]
        flags[i, 0] = _boundary_dist(x, y, A) <= tol and _boundary_dist(x, y, B) <= tol
    n_shared = 0
    for i in range(k):
        j = (i + 1) % k
        flags[i, 1] = False
        if flags[i, 0] and flags[j, 0]:
            mx = 0.5 * (clean[i, 0] + clean[j, 0])
            my = 0.5 * (clean[i, 1] + clean[j, 1])
            if _boundary_dist(mx, my, A) <= tol and _boundary_dist(mx, my, B) <= tol:
                flags[i, 1] = True
                n_shared += 1

    # Crossing points: isolated vertices on both boundaries, and one point (the middle) per
    # straight stretch of shared edges.
    m = 0
    ncross = 0
    nruns = 0
    for i in range(k):
        if flags[i, 0]:
            cross_out[ncross, 0] = clean[i, 0] + rx
            cross_out[ncross, 1] = clean[i, 1] + ry
            ncross += 1
            if not flags[i, 1] and not flags[(i - 1) % k, 1]:
                pts[m, 0] = clean[i, 0]
                pts[m, 1] = clean[i, 1]
                m += 1
    if n_shared > 0:
        for e in range(k):
            if not flags[e, 1]:
                continue
            # edge e starts a run unless the previous edge is shared and collinear with it
            h = (e - 1) % k
            if flags[h, 1]:
                sx = clean[h, 0]
                sy = clean[h, 1]
                ex_ = clean[(e + 1) % k, 0]
                ey_ = clean[(e + 1) % k, 1]
                L = math.hypot(ex_ - sx, ey_ - sy)
                dv = abs((ex_ - sx) * (clean[e, 1] - sy) - (ey_ - sy) * (clean[e, 0] - sx)) / L
                if dv <= tol:
                    continue
            # extend the run while the next edge is shared and stays on the run's line
            last = (e + 1) % k
            steps = 1
            while steps < k:
                nxt = (last + 1) % k
                if not flags[last, 1] or nxt == e:
                    break
                sx = clean[e, 0]
                sy = clean[e, 1]
                L = math.hypot(clean[nxt, 0] - sx, clean[nxt, 1] - sy)
                dv = (
                    abs(
                        (clean[nxt, 0] - sx) * (clean[last, 1] - sy)
                        - (clean[nxt, 1] - sy) * (clean[last, 0] - sx)
                    )
                    / L
                )
                if dv > tol:
                    break
                last = nxt
                steps += 1
            pts[m, 0] = 0.5 * (clean[e, 0] + clean[last, 0])
            pts[m, 1] = 0.5 * (clean[e, 1] + clean[last, 1])
            m += 1
            runs[nruns, 1] = clean[last, 0] - clean[e, 0]
            runs[nruns, 2] = clean[last, 1] - clean[e, 1]
            runs[nruns, 0] = math.hypot(runs[nruns, 1], runs[nruns, 2])
            nruns += 1
        if n_shared == k:
            # the whole overlap boundary is shared (identical outlines): nothing crosses
            m = 0

    # Merge crossing points that coincide (defensive: runs and isolated points are disjoint).
    mm = 0
    for i in range(m):
        dup = False
        for j in range(mm):
            if math.hypot(pts[i, 0] - pts[j, 0], pts[i, 1] - pts[j, 1]) <= tol:
                dup = True
                break
        if not dup:
            pts[mm, 0] = pts[i, 0]
            pts[mm, 1] = pts[i, 1]
            mm += 1
    m = mm

    case = -1
    if m >= 2:
        mx = 0.0
        my = 0.0
        for i in range(m):
            mx += pts[i, 0]
            my += pts[i, 1]
        mx /= m
        my /= m
        sxx = 0.0
        syy = 0.0
        sxy = 0.0
        for i in range(m):
            ux = pts[i, 0] - mx
            uy = pts[i, 1] - my
            sxx += ux * ux
            syy += uy * uy
            sxy += ux * uy
        if _axis_from_moments(sxx, syy, sxy, d):
            case = _CROSSINGS
    if case < 0 and nruns > 0:
        # the longest shared stretch, unless a non-parallel one is as long (identical squares)
        rb = int(np.argmax(runs[:nruns, 0]))
        tie = False
        for i in range(nruns):
            if i != rb and runs[i, 0] >= runs[rb, 0] - tol:
                if not _parallel(runs[i, 1], runs[i, 2], runs[rb, 1], runs[rb, 2]):
                    tie = True
        if runs[rb, 0] > tol and not tie:
            d[0] = runs[rb, 1]
            d[1] = runs[rb, 2]
            case = _SHARED
    if case < 0 and m == 1:
        if _edge_interior(pts[0, 0], pts[0, 1], A, tol, d) or _edge_interior(
            pts[0, 0], pts[0, 1], B, tol, d
        ):
            case = _SINGLE
    if case < 0:
        if _inside_all(B, A, tol):
            if _nearest_edge(cx, cy, A, tol, d):
                case = _CONTAINED
        elif _covered(A, area, tol) if general else _inside_all(A, B, tol):
            if _nearest_edge(cx, cy, B, tol, d, general):
                case = _CONTAINED
    if case < 0 and _polygon_axis(clean, k, cx, cy, d):
        case = _OVERLAP_AXIS
    if case < 0:
        case = _fallback_centres(A, B, tol, d)

    for i in range(k):
        poly_out[i, 0] = clean[i, 0] + rx
        poly_out[i, 1] = clean[i, 1] + ry
    fout[0] = cx + rx
    fout[1] = cy + ry
    fout[2] = _normalise_angle(d[0], d[1])
    fout[3] = area
    iout[1] = case
    iout[2] = k
    iout[3] = ncross


@njit(cache=True)
def _covered(A, area, tol):
    """Whether convex CCW A lies inside the other polygon, from the overlap area ``area``: the
    overlap is then A itself (to the rule's tolerance, tol times A's perimeter). For a
    non-convex polygon corners inside do not imply the whole (a notch can cut through A)."""
    n = A.shape[0]
    a, _, _ = _area_centroid(A, n)
    perim = 0.0
    for i in range(n):
        j = (i + 1) % n
        perim += math.hypot(A[j, 0] - A[i, 0], A[j, 1] - A[i, 1])
    return area >= a - tol * perim


@njit(cache=True)
def _contact_kernel(o1, o2, poly, cross, fout, iout):
    """The rule for a batch: o1 (B, nA, 2), o2 (B, nB, 2); poly, cross (B, >= nA + nB, 2)."""
    _contact_rows(o1, o2, poly, cross, fout, iout, False)


@njit(cache=True)
def _contact_rows(o1, o2, poly, cross, fout, iout, general):
    """:func:`_contact_kernel` with :func:`_contact_pair`'s ``general`` flag (then poly and
    cross need _buf_size(nA, nB) rows)."""
    na = o1.shape[1]
    nb = o2.shape[1]
    A = np.empty((na, 2))
    B = np.empty((nb, 2))
    rows = _buf_size(na, nb)
    buf1 = np.empty((rows, 2))
    buf2 = np.empty((rows, 2))
    clean = np.empty((rows, 2))
    pts = np.empty((rows, 2))
    runs = np.empty((rows, 3))
    flags = np.zeros((rows, 2), dtype=np.bool_)
    d = np.zeros(2)
    for b in range(o1.shape[0]):
        _contact_pair(
            o1[b],
            o2[b],
            A,
            B,
            buf1,
            buf2,
            clean,
            pts,
            runs,
            flags,
            d,
            poly[b],
            cross[b],
            fout[b],
            iout[b],
            general,
        )


@njit(cache=True)
def contact_workspace(na, nb):
    """Work arrays for :func:`contact_convex_into` on convex polygons of ``na`` and ``nb``
    vertices (allocate once, reuse for every call: the hot loops of the run-out)."""
    rows = _buf_size(na, nb)
    m = max_vertices(na, nb)
    return (
        np.empty((na, 2)),
        np.empty((nb, 2)),
        np.empty((rows, 2)),
        np.empty((rows, 2)),
        np.empty((rows, 2)),
        np.empty((rows, 2)),
        np.empty((rows, 3)),
        np.zeros((rows, 2), dtype=np.bool_),
        np.zeros(2),
        np.empty((m, 2)),
        np.empty((m, 2)),
    )


@njit(cache=True)
def contact_convex_into(A, B, fout, iout, work):
    """:func:`contact_convex` with the work arrays of :func:`contact_workspace` (same polygon
    sizes) instead of allocating them: the same compiled rule, bit-identical results."""
    Aw, Bw, buf1, buf2, clean, pts, runs, flags, d, poly, cross = work
    _contact_pair(A, B, Aw, Bw, buf1, buf2, clean, pts, runs, flags, d, poly, cross, fout, iout,
                  False)  # fmt: skip


@njit(cache=True)
def contact_convex(A, B, fout, iout):
    """The geometric rule for one pair of convex polygons, callable from other ``@njit`` code.

    ``A`` (nA, 2) and ``B`` (nB, 2) [m] are convex polygons with nA, nB >= 3 vertices in either
    orbit direction (e.g. a vehicle outline and a static obstacle); they are not validated here
    (use :func:`geometric_contact` from Python for checked input). Writes
    ``fout[0:4] = [poi_x, poi_y, angle, area]`` (float64) and ``iout[0:4] = [contact, case,
    n_poly, n_cross]`` (integer; ``case`` indexes :data:`CASE_NAMES`), exactly as one entry of
    :func:`geometric_contact_batch` (all zero without contact). For two quadrilaterals the result
    is bit-identical to the batch kernel's (it runs the batch kernel on a batch of one).
    Allocates its workspace on every call.
    """
    _contact_one(A, B, fout, iout, False)


@njit(cache=True)
def _contact_one(A, B, fout, iout, general):
    """One pair through :func:`_contact_rows` as a batch of one: the same compiled code as the
    simulation's (compiling the rule once more for single pairs would cost seconds on a fresh
    install); ``general`` as :func:`_contact_pair`'s (then the buffers get the work rows)."""
    na = A.shape[0]
    nb = B.shape[0]
    rows = _buf_size(na, nb) if general else max_vertices(na, nb)
    poly = np.empty((1, rows, 2))
    cross = np.empty((1, rows, 2))
    fo = np.empty((1, 4))
    io = np.empty((1, 4), dtype=np.int64)
    _contact_rows(
        np.ascontiguousarray(A).reshape((1, na, 2)),
        np.ascontiguousarray(B).reshape((1, nb, 2)),
        poly,
        cross,
        fo,
        io,
        general,
    )
    for k in range(4):
        fout[k] = fo[0, k]
        iout[k] = io[0, k]


@njit(cache=True)
def overlap_convex_into(o1, o2, A, B):
    """:func:`overlap_convex` of convex polygons ``o1`` (nA, 2) and ``o2`` (nB, 2) with the work
    arrays ``A`` (nA, 2) and ``B`` (nB, 2) instead of allocating them (for compiled loops over
    many pairs): the same separating-axis test, the same answer."""
    rx, ry, tol = _prepare(o1, o2, A, B)
    return not (_separated(A, B, tol) or _separated(B, A, tol))


@njit(cache=True)
def _overlap_kernel(o1, o2, out):
    """Separating-axis test on the edge normals of both convex outlines, (B, nA, 2), (B, nB, 2)."""
    A = np.empty((o1.shape[1], 2))
    B = np.empty((o2.shape[1], 2))
    for b in range(o1.shape[0]):
        out[b] = overlap_convex_into(o1[b], o2[b], A, B)


@njit(cache=True)
def overlap_convex(A, B):
    """True when convex polygons ``A`` (nA, 2) and ``B`` (nB, 2) [m] overlap or touch.

    Callable from other ``@njit`` code. Separating-axis test on the edge normals of both
    polygons, with the tolerance of the geometric rule (``REL_TOL`` times the longest edge of
    either polygon, computed on counter-clockwise copies relative to the mean of all vertices);
    for two quadrilaterals the same answer as :func:`outlines_overlap_batch`. Input is not
    validated (nA, nB >= 3, convex, either orbit direction).
    """
    return overlap_convex_into(A, B, np.empty((A.shape[0], 2)), np.empty((B.shape[0], 2)))


@njit(cache=True)
def _separated(P, Q, tol):
    """True when all corners of Q lie more than tol outside one edge of CCW P."""
    npp = P.shape[0]
    nq = Q.shape[0]
    for k in range(npp):
        j = k + 1 if k + 1 < npp else 0
        ex = P[j, 0] - P[k, 0]
        ey = P[j, 1] - P[k, 1]
        L = math.hypot(ex, ey)
        far = True
        for i in range(nq):
            if (ex * (Q[i, 1] - P[k, 1]) - ey * (Q[i, 0] - P[k, 0])) / L >= -tol:
                far = False
                break
        if far:
            return True
    return False


@njit(cache=True)
def is_convex(P):
    """True when polygon ``P`` (n, 2), n >= 3, is convex with positive area and no repeated
    corner (either orbit direction): the test :func:`geometric_contact` validates outlines with.
    Callable from other ``@njit`` code."""
    n = P.shape[0]
    if n < 3:
        return False
    _, reason = _check_outlines(np.ascontiguousarray(P).reshape((1, n, 2)))
    return reason == 0


@njit(cache=True)
def _inside_polygon(px, py, Q):
    """Whether p lies inside polygon Q (n, 2) of either orientation (crossing number; a point on
    the boundary may go either way: callers test the boundary with a tolerance first)."""
    n = Q.shape[0]
    inside = False
    j = n - 1
    for i in range(n):
        yi = Q[i, 1]
        yj = Q[j, 1]
        if (yi > py) != (yj > py):
            x = Q[i, 0] + (py - yi) * (Q[j, 0] - Q[i, 0]) / (yj - yi)
            if px < x:
                inside = not inside
        j = i
    return inside


@njit(cache=True)
def _segments_within(ax, ay, bx, by, cx, cy, dx, dy, tol):
    """Whether segments ab and cd come within tol of each other (crossing or near)."""
    o1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    o2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    o3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    o4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    if ((o1 > 0.0 and o2 < 0.0) or (o1 < 0.0 and o2 > 0.0)) and (
        (o3 > 0.0 and o4 < 0.0) or (o3 < 0.0 and o4 > 0.0)
    ):
        return True
    return (
        _seg_dist(ax, ay, cx, cy, dx, dy) <= tol
        or _seg_dist(bx, by, cx, cy, dx, dy) <= tol
        or _seg_dist(cx, cy, ax, ay, bx, by) <= tol
        or _seg_dist(dx, dy, ax, ay, bx, by) <= tol
    )


@njit(cache=True)
def _overlap_general(o1, o2):
    """Overlap-or-touch of convex o1 and any simple polygon o2 (:func:`_touching`) on the copies
    and with the tolerance of :func:`overlap_convex`."""
    A = np.empty((o1.shape[0], 2))
    B = np.empty((o2.shape[0], 2))
    _, _, tol = _prepare(o1, o2, A, B)
    return _touching(A, B, tol)


@njit(cache=True)
def _touching(A, B, tol):
    """Whether polygons A and B (any simple ones) overlap or come within tol: some edge of one
    comes within tol of an edge of the other, or one lies inside the other (then so does its
    first corner)."""
    na = A.shape[0]
    nb = B.shape[0]
    for k in range(na):
        k2 = k + 1 if k + 1 < na else 0
        for i in range(nb):
            i2 = i + 1 if i + 1 < nb else 0
            if _segments_within(
                A[k, 0], A[k, 1], A[k2, 0], A[k2, 1], B[i, 0], B[i, 1], B[i2, 0], B[i2, 1], tol
            ):
                return True
    return _inside_polygon(A[0, 0], A[0, 1], B) or _inside_polygon(B[0, 0], B[0, 1], A)


@njit(cache=True)
def overlap_polygon(A, P):
    """True when convex ``A`` (nA, 2) (a vehicle outline) and simple polygon ``P`` (nP, 2) [m],
    convex or not, either orbit direction, overlap or touch. Callable from other ``@njit`` code.

    A convex P (:func:`is_convex`) goes through :func:`overlap_convex`, so the answer is the
    same. Otherwise: some edge pair crosses or comes within the rule's tolerance (``REL_TOL``
    times the longest edge), or one polygon lies inside the other. The two tolerance conventions
    differ only for outlines a few nanometres apart (the separating-axis test on edge normals
    only counts a corner-to-corner gap up to about 1.4 tol as touching). Input is not validated.
    """
    if is_convex(P):
        return overlap_convex(A, P)
    return _overlap_general(A, P)


@njit(cache=True)
def _contact_general(A, P, fout, iout):
    """:func:`contact_polygon`'s rule for any simple P (no convexity dispatch)."""
    _contact_one(A, P, fout, iout, True)


@njit(cache=True)
def contact_polygon(A, P, fout, iout):
    """The geometric rule for convex ``A`` (nA, 2) (a vehicle outline) against simple polygon
    ``P`` (nP, 2) [m], convex or not, either orbit direction. Callable from other ``@njit`` code;
    same output layout as :func:`contact_convex`: ``fout[0:4] = [poi_x, poi_y, angle, area]``,
    ``iout[0:4] = [contact, case, n_poly, n_cross]`` (``case`` indexes :data:`CASE_NAMES`).

    A convex P (:func:`is_convex`) goes through :func:`contact_convex`: bit-identical results.
    Otherwise the overlap is P clipped by the convex A (Sutherland-Hodgman; where the overlap
    falls apart in pieces the clipped polygon joins them by zero-width bridges along A's edges,
    which change neither area nor centroid); POI = its centroid; the plane comes from the
    crossings of the two outlines by the same rules as for convex pairs (the bridge ends are
    crossings, so two prongs of a U give two or more). ``n_poly`` may exceed nA + nP.
    Input is not validated. Allocates its workspace on every call.
    """
    if is_convex(P):
        contact_convex(A, P, fout, iout)
    else:
        _contact_general(A, P, fout, iout)


# --------------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _check_outlines(o):
    """(index, reason) of the first invalid outline in o (B, n, 2), (-1, 0) if all are valid.

    reason 1: a coordinate is not finite; 2: not convex or zero area (cross products of
    consecutive edges must share one sign, up to rounding, and not all vanish; for n > 4 the
    boundary must also turn once around, no more, and never double back, which rules out star
    polygons; with n <= 4 vertices same-sign turns already imply that); 3: an edge of zero length
    (a repeated corner), which leaves an edge direction undefined.
    """
    if o.shape[1] == 4:
        # a constant vertex count lets the compiler unroll the loops (the batch hot path)
        return _check_outlines_n(o, 4)
    return _check_outlines_n(o, o.shape[1])


@njit(cache=True)
def _check_outlines_n(o, n):
    for b in range(o.shape[0]):
        for i in range(n):
            if not (math.isfinite(o[b, i, 0]) and math.isfinite(o[b, i, 1])):
                return b, 1
        longest = 0.0
        shortest = np.inf
        for i in range(n):
            j = (i + 1) % n
            e = math.hypot(o[b, j, 0] - o[b, i, 0], o[b, j, 1] - o[b, i, 1])
            longest = max(longest, e)
            shortest = min(shortest, e)
        if shortest <= 1e-12 * longest:
            return b, 3
        big = 0.0
        lo = np.inf
        hi = -np.inf
        for i in range(n):
            j = (i + 1) % n
            k = (i + 2) % n
            e0x = o[b, j, 0] - o[b, i, 0]
            e0y = o[b, j, 1] - o[b, i, 1]
            e1x = o[b, k, 0] - o[b, j, 0]
            e1y = o[b, k, 1] - o[b, j, 1]
            cr = e0x * e1y - e0y * e1x
            big = max(big, abs(cr))
            lo = min(lo, cr)
            hi = max(hi, cr)
        slack = 1e-12 * big
        if not (big > 0.0 and (lo >= -slack or hi <= slack)):
            return b, 2
        if n > 4:
            turn = 0.0
            for i in range(n):
                j = (i + 1) % n
                k = (i + 2) % n
                e0x = o[b, j, 0] - o[b, i, 0]
                e0y = o[b, j, 1] - o[b, i, 1]
                e1x = o[b, k, 0] - o[b, j, 0]
                e1y = o[b, k, 1] - o[b, j, 1]
                cr = e0x * e1y - e0y * e1x
                dot = e0x * e1x + e0y * e1y
                if dot < 0.0 and abs(cr) <= slack:
                    return b, 2  # the boundary doubles back on itself
                turn += math.atan2(cr, dot)
            if abs(abs(turn) - 2.0 * math.pi) > 1e-6:
                return b, 2
    return -1, 0


def _as_outlines(o, name: str) -> np.ndarray:
    """Validate outlines: finite, shape (B, 4, 2) or (4, 2), convex, positive area."""
    arr = np.asarray(o, dtype=float)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 2):
        raise ValueError(f"{name}: expected shape (B, 4, 2) or (4, 2), got {np.shape(o)}")
    return _validated(np.ascontiguousarray(arr), name)


def _validated(arr: np.ndarray, name: str) -> np.ndarray:
    """Check outlines arr (B, n, 2) with _check_outlines; ValueError naming argument and index."""
    bad, reason = _check_outlines(arr)
    if reason == 1:
        raise ValueError(f"{name}[{bad}]: corner coordinates must be finite")
    if reason == 2:
        what = "quadrilateral" if arr.shape[1] == 4 else "polygon"
        raise ValueError(f"{name}[{bad}]: outline must be a convex {what} with positive area")
    if reason == 3:
        raise ValueError(f"{name}[{bad}]: outline has two coincident corners (an edge of length 0)")
    return arr


@dataclass(frozen=True, eq=False)
class ContactResult:
    """The geometric rule for one pair of outlines.

    ``contact``: the outlines overlap or touch. ``poi`` [m] and ``contact_plane_angle`` [rad, in
    (-pi/2, pi/2], direction of the tangent] are None without contact. ``overlap_area`` [m^2] is 0
    when the outlines only touch. ``overlap`` (K, 2) is the overlap polygon (counter-clockwise; the
    touching segment or point when the area is 0; empty without contact). ``crossings`` (M, 2)
    are the overlap vertices on both boundaries (the paper's intersection points). ``case`` names
    the contact-plane rule that applied (see :mod:`crashviz.model.contact`).
    """

    contact: bool
    poi: tuple[float, float] | None
    contact_plane_angle: float | None
    overlap_area: float
    overlap: np.ndarray
    crossings: np.ndarray
    case: str

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (no arrays of vertices)."""
        return {
            "contact": self.contact,
            "poi": None if self.poi is None else [self.poi[0], self.poi[1]],
            "contact_plane_angle": self.contact_plane_angle,
            "overlap_area": self.overlap_area,
            "case": self.case,
        }


@dataclass(frozen=True, eq=False)
class ContactBatch:
    """The geometric rule for a batch of B pairs; never contains NaN.

    ``contact`` (B,) bool; ``poi`` (B, 2) [m] and ``contact_plane_angle`` (B,) [rad] are 0 where
    ``contact`` is False; ``overlap_area`` (B,) [m^2]; ``overlap`` (B, 8, 2) with ``overlap_count``
    (B,) valid rows; ``crossings`` (B, 8, 2) with ``crossing_count`` (B,); ``case`` (B,) indices
    into :data:`CASE_NAMES`.
    """

    contact: np.ndarray
    poi: np.ndarray
    contact_plane_angle: np.ndarray
    overlap_area: np.ndarray
    overlap: np.ndarray
    overlap_count: np.ndarray
    crossings: np.ndarray
    crossing_count: np.ndarray
    case: np.ndarray

    def __len__(self) -> int:
        return int(self.contact.shape[0])

    @property
    def case_names(self) -> list[str]:
        return [CASE_NAMES[int(c)] for c in self.case]

    def result(self, i: int) -> ContactResult:
        """Entry i as a :class:`ContactResult`."""
        return _result(
            bool(self.contact[i]),
            int(self.case[i]),
            self.poi[i],
            float(self.contact_plane_angle[i]),
            float(self.overlap_area[i]),
            self.overlap[i, : self.overlap_count[i]],
            self.crossings[i, : self.crossing_count[i]],
        )


def _result(contact, case, poi, angle, area, overlap, crossings) -> ContactResult:
    if not contact:
        return ContactResult(False, None, None, 0.0, np.empty((0, 2)), np.empty((0, 2)), "none")
    return ContactResult(
        contact=True,
        poi=(float(poi[0]), float(poi[1])),
        contact_plane_angle=angle,
        overlap_area=area,
        overlap=overlap.copy(),
        crossings=crossings.copy(),
        case=CASE_NAMES[case],
    )


def geometric_contact_batch(outlines1, outlines2) -> ContactBatch:
    """The geometric rule for B pairs of outlines, each (B, 4, 2) [m] (or (4, 2) for B = 1).

    Outlines are convex quadrilaterals in either orbit direction, usually from
    :func:`crashviz.model.vehicle.outline_world`. Raises ValueError naming the argument and batch index
    for non-finite, non-convex or zero-area outlines, or mismatched batch sizes.
    """
    o1 = _as_outlines(outlines1, "outline1")
    o2 = _as_outlines(outlines2, "outline2")
    if o1.shape[0] != o2.shape[0]:
        if o1.shape[0] == 1:
            o1 = np.ascontiguousarray(np.broadcast_to(o1, o2.shape))
        elif o2.shape[0] == 1:
            o2 = np.ascontiguousarray(np.broadcast_to(o2, o1.shape))
        else:
            raise ValueError(
                f"outline2: batch size {o2.shape[0]} does not match outline1's {o1.shape[0]}"
            )
    n = o1.shape[0]
    poly = np.zeros((n, MAX_VERTICES, 2))
    cross = np.zeros((n, MAX_VERTICES, 2))
    fout = np.zeros((n, 4))
    iout = np.zeros((n, 4), dtype=np.int64)
    _contact_kernel(o1, o2, poly, cross, fout, iout)
    return ContactBatch(
        contact=iout[:, 0].astype(bool),
        poi=fout[:, :2],
        contact_plane_angle=fout[:, 2],
        overlap_area=fout[:, 3],
        overlap=poly,
        overlap_count=iout[:, 2],
        crossings=cross,
        crossing_count=iout[:, 3],
        case=iout[:, 1].astype(np.int8),
    )


def geometric_contact(outline1, outline2) -> ContactResult:
    """The geometric rule for one pair of outlines [m]: POI, contact plane, overlap.

    Each outline is a convex polygon (n, 2) with n >= 3 vertices in either orbit direction: a
    vehicle outline (4, 2) or, e.g., a static obstacle. Raises ValueError naming the argument for
    a wrong shape, non-finite, non-convex or zero-area polygons and repeated corners. Same rule,
    tolerance and result as :func:`contact_convex` (and, for two quadrilaterals, bit for bit as
    :func:`geometric_contact_batch`).
    """
    o1 = _as_single(outline1, "outline1")
    o2 = _as_single(outline2, "outline2")
    m = max_vertices(o1.shape[0], o2.shape[0])
    poly = np.zeros((1, m, 2))
    cross = np.zeros((1, m, 2))
    fout = np.zeros((1, 4))
    iout = np.zeros((1, 4), dtype=np.int64)
    _contact_kernel(
        np.ascontiguousarray(o1)[None], np.ascontiguousarray(o2)[None], poly, cross, fout, iout
    )
    f, k = fout[0], iout[0]
    return _result(
        bool(k[0]), int(k[1]), f[:2], float(f[2]), float(f[3]), poly[0, : k[2]], cross[0, : k[3]]
    )


def _as_single(o, name: str) -> np.ndarray:
    """Validate one outline: a convex polygon (n, 2), n >= 3; returns it C-contiguous (n, 2)."""
    arr = np.asarray(o, dtype=float)
    if arr.ndim != 2 or arr.shape[0] < 3 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (n, 2) with n >= 3 vertices, got {arr.shape}")
    return _validated(np.ascontiguousarray(arr)[None], name)[0]


def outlines_overlap_batch(outlines1, outlines2) -> np.ndarray:
    """(B,) bool: the outlines overlap or touch (separating-axis test, tolerance as the rule)."""
    o1 = _as_outlines(outlines1, "outline1")
    o2 = _as_outlines(outlines2, "outline2")
    o1, o2 = np.broadcast_arrays(o1, o2)
    out = np.zeros(o1.shape[0], dtype=np.bool_)
    _overlap_kernel(np.ascontiguousarray(o1), np.ascontiguousarray(o2), out)
    return out


def outlines_overlap(outline1, outline2) -> bool:
    """True when two outlines [m] overlap or touch (touching counts as overlap).

    Each outline is a convex polygon (n, 2), n >= 3 (validated as in :func:`geometric_contact`);
    the test is :func:`overlap_convex`, for two quadrilaterals the same as
    :func:`outlines_overlap_batch`.
    """
    o1 = _as_single(outline1, "outline1")
    o2 = _as_single(outline2, "outline2")
    return bool(overlap_convex(o1, o2))


def outline_distance_batch(outlines1, outlines2) -> np.ndarray:
    """(B,) distance [m] between two convex outlines, 0 where they overlap or touch.

    For two disjoint convex polygons the shortest distance is attained at a vertex of one and an
    edge of the other, so it is the minimum over every vertex-to-edge distance both ways (16 + 16
    for two quadrilaterals, :func:`_distance_kernel`); overlap is the separating-axis test of
    :func:`outlines_overlap_batch`. Outlines (B, n, 2) or (n, 2), validated as there.
    """
    o1 = _as_outlines(outlines1, "outline1")
    o2 = _as_outlines(outlines2, "outline2")
    o1, o2 = np.broadcast_arrays(o1, o2)
    o1 = np.ascontiguousarray(o1)
    o2 = np.ascontiguousarray(o2)
    d = _distance_kernel(o1, o2)
    over = np.zeros(o1.shape[0], dtype=np.bool_)
    _overlap_kernel(o1, o2, over)
    return np.where(over, 0.0, d)


@njit(cache=True)
def pair_distance(o1, o2, k):
    """Smallest vertex-to-edge distance both ways between outlines o1[k] (n, 2) and o2[k]
    (m, 2): their distance when they do not overlap. Callable from other ``@njit`` code."""
    best = np.inf
    for side in range(2):
        p = o1 if side == 0 else o2
        q = o2 if side == 0 else o1
        m = q.shape[1]
        dmin = np.inf
        for i in range(p.shape[1]):
            for e in range(m):
                e2 = e + 1 if e + 1 < m else 0
                ax = q[k, e, 0]
                ay = q[k, e, 1]
                abx = q[k, e2, 0] - ax
                aby = q[k, e2, 1] - ay
                apx = p[k, i, 0] - ax
                apy = p[k, i, 1] - ay
                den = max(abx * abx + aby * aby, 1e-300)
                u = min(max((apx * abx + apy * aby) / den, 0.0), 1.0)
                rx = apx - u * abx
                ry = apy - u * aby
                dmin = min(dmin, rx * rx + ry * ry)
        best = min(best, math.sqrt(dmin))
    return best


@njit(cache=True)
def _distance_kernel(o1, o2):
    """(B,) smallest vertex-to-edge distance both ways between outlines (B, n, 2), (B, m, 2)."""
    b = o1.shape[0]
    out = np.empty(b)
    for k in range(b):
        out[k] = pair_distance(o1, o2, k)
    return out


def advance_pose(x, y, heading, vx, vy, yaw_rate, dt=PENETRATION_TIME):
    """Move a pose on for ``dt`` [s] at constant CoG velocity (vx, vy) [m/s] and yaw rate [rad/s].

    This is the paper's penetration step: after first contact the vehicles continue without
    impact forces. The CoG velocity stays fixed in the ground frame (the body turns under it), so
    the path is straight. Returns (x, y, heading) [m, m, rad]; the heading is not wrapped so that
    it stays continuous. Broadcasts like numpy (floats in, floats out).
    """
    if all(type(a) is float for a in (x, y, heading, vx, vy, yaw_rate, dt)):
        # plain floats: the same IEEE double arithmetic without numpy's per-call overhead
        return x + vx * dt, y + vy * dt, heading + yaw_rate * dt
    x2 = np.add(x, np.multiply(vx, dt))
    y2 = np.add(y, np.multiply(vy, dt))
    h2 = np.add(heading, np.multiply(yaw_rate, dt))
    if np.ndim(x2) == 0 and np.ndim(y2) == 0 and np.ndim(h2) == 0:
        return float(x2), float(y2), float(h2)
    return x2, y2, h2


def first_contact_time(
    overlaps: Callable[[float], bool], t_lo: float, t_hi: float, tol: float = 1e-10
) -> float:
    """Earliest time [s] at which ``overlaps(t)`` becomes True, by bisection to ``tol`` [s].

    ``overlaps(t_lo)`` must be False and ``overlaps(t_hi)`` True (ValueError otherwise). Returns a
    time at which ``overlaps`` is True and which is less than ``tol`` after the last time found
    free. Assumes a single transition in [t_lo, t_hi], which holds for the short intervals
    a simulation step spans.
    """
    if not (t_hi > t_lo):
        raise ValueError(f"first_contact_time: t_hi ({t_hi}) must be greater than t_lo ({t_lo})")
    if not tol > 0:
        raise ValueError(f"first_contact_time: tol must be > 0, got {tol}")
    if overlaps(t_lo):
        raise ValueError(f"first_contact_time: outlines already overlap at t_lo = {t_lo}")
    if not overlaps(t_hi):
        raise ValueError(f"first_contact_time: outlines do not overlap at t_hi = {t_hi}")
    lo, hi = float(t_lo), float(t_hi)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:  # float resolution reached
            break
        if overlaps(mid):
            hi = mid
        else:
            lo = mid
    return hi
