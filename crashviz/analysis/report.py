"""Figures and the self-contained HTML report of a study.

Figures use matplotlib's object API (``Figure`` + Agg canvas, no pyplot state), so they can be
drawn in any thread or worker and never open a window. Each figure is saved as PNG and SVG; the
HTML report inlines the SVGs, so ``report.html`` is one file that opens anywhere.

Everything here reads the study's outputs (summary dict, paired situations, sensitivity points);
no number is computed here that the summary does not already hold, except plotting positions.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import rc_context
from matplotlib.figure import Figure

from crashviz.analysis.study.executor import write_atomic
from crashviz.analysis.study.metrics import (
    SYSTEMS,
    SensitivityPoint,
    Situation,
    delta_v_cdfs,
    pair_situations,
    sensitivity_points,
)
from crashviz.analysis.validation import PREDICTION_FRICTION, run_validation, validation_summary
from crashviz.core import params as params_schema
from crashviz.core.htmltext import Markup, esc
from crashviz.core.params import PENETRATION_TIME
from crashviz.core.units import ms_to_kmh
from crashviz.model.injury import CURVES
from crashviz.sim import systems

# The paper's results, for side-by-side orientation (its cases are CEDATU accidents, not ours).
PAPER: dict[str, Any] = {
    "avoided": "20 of 32",
    "baseline": 31.8,
    "system_incl_avoided": 8.8,
    "system_excl_avoided": 22.9,
    "reduction_pct": 72.0,
    "sliding_remaining": "4 of 10",
    "full": {
        "cases": 11,
        "mean_poi_distance_m": 0.26,
        "mean_abs_delta_v_dev_kmh": 2.13,
        "max_abs_delta_v_dev_kmh": 11.2,
    },
    "sliding": {
        "cases": 5,
        "mean_poi_distance_m": 0.21,
        "mean_abs_delta_v_dev_kmh": 9.56,
        "max_abs_delta_v_dev_kmh": 27.0,
    },
}

_SENS_KEYS = ("mean_poi_distance_m", "mean_abs_delta_v_dev_kmh", "max_abs_delta_v_dev_kmh")

FULL_COLOR = "#1f77b4"
SLIDING_COLOR = "#d62728"
BASE_COLOR = "#555555"
SYSTEM_COLOR = "#2ca02c"


def _figure(width: float = 6.4, height: float = 4.0) -> Figure:
    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    return fig


def figure_sensitivity(points: Sequence[SensitivityPoint]) -> Figure:
    """The layout of the paper's Fig. 6 -- |delta-v deviation| [km/h] over POI distance [m],
    panels full and sliding -- for the study's manual-contact cases. On the shipped library the
    manual POIs are synthetic perturbations of the rule, and the title says so.

    One marker per case and vehicle; the split follows the manual reconstruction's impact type.
    """
    fig = _figure(9.0, 4.1)
    fig.suptitle(
        "Manual POI/CP vs the geometric rule (library: synthetic perturbations of the rule, "
        "not reconstructions)",
        fontsize=10,
    )
    axes = fig.subplots(1, 2, sharey=True)
    ymax = max([ms_to_kmh(p.abs_dev) for p in points] + [1.0]) * 1.1
    xmax = max([p.poi_distance_m for p in points] + [0.1]) * 1.1
    for ax, split, color in zip(
        axes, ("full", "sliding"), (FULL_COLOR, SLIDING_COLOR), strict=True
    ):
        pts = [p for p in points if p.impact == split]
        for veh, marker in ((1, "o"), (2, "s")):
            sel = [p for p in pts if p.vehicle == veh]
            ax.scatter(
                [p.poi_distance_m for p in sel],
                [ms_to_kmh(p.abs_dev) for p in sel],
                marker=marker,
                facecolors=color if veh == 1 else "none",
                edgecolors=color,
                label=f"vehicle {veh}",
            )
        n = len({p.case_id for p in pts})
        ax.set_title(f"{split} impacts ({n} case{'' if n == 1 else 's'})")
        ax.set_xlabel("distance between manual and geometric POI [m]")
        ax.set_xlim(0, xmax)
        ax.set_ylim(0, ymax)
        ax.grid(True, alpha=0.3)
        if pts:
            ax.legend(loc="upper left", frameon=False)
    axes[0].set_ylabel("|delta-v manual - geometric| [km/h]")
    return fig


def figure_poi_uncertainty(per_case: Sequence[Mapping[str, Any]]) -> Figure:
    """Per case and vehicle the 5-95 % range of delta-v [km/h] over POIs drawn from the overlap
    (line), its median (dot) and the geometric rule's value (cross), sorted by the range's width
    and coloured by the rule's impact type."""
    items = [
        (p, i)
        for p in per_case
        if p.get("impact") in ("full", "sliding") and p.get("samples")
        for i in (0, 1)
    ]
    items.sort(key=lambda t: t[0]["width_kmh"][t[1]])
    fig = _figure(7.5, max(3.0, 0.16 * len(items) + 1.2))
    ax = fig.subplots()
    for y, (p, i) in enumerate(items):
        color = SLIDING_COLOR if p["impact"] == "sliding" else FULL_COLOR
        ax.plot([p["p05_kmh"][i], p["p95_kmh"][i]], [y, y], color=color, lw=2.2, alpha=0.8)
        ax.plot(p["median_kmh"][i], y, "o", color=color, ms=3.5)
        ax.plot(p["rule_delta_v_kmh"][i], y, "x", color="#222222", ms=4)
    ax.set_yticks(range(len(items)))
    ax.set_yticklabels([f"{p['case_id'][:2]} v{i + 1}" for p, i in items], fontsize=6)
    ax.set_xlabel("delta-v [km/h]: 5-95 % range over POIs and planes drawn in the overlap")
    ax.set_ylim(-1, max(len(items), 1))
    ax.grid(True, axis="x", alpha=0.3)
    for label, color in (("full (rule)", FULL_COLOR), ("sliding (rule)", SLIDING_COLOR)):
        ax.plot([], [], color=color, lw=2.2, label=label)
    ax.plot([], [], "x", color="#222222", label="geometric rule")
    ax.legend(loc="lower right", frameon=False, fontsize=8)
    ax.set_title("POI uncertainty per case and vehicle (sorted by width)", fontsize=10)
    return fig


def figure_delta_v_cdf(situations: Sequence[Situation], system: str = "CMS") -> Figure:
    """Per-vehicle delta-v CDFs [km/h]: baseline vs ``system`` (its name in the legend; avoided
    at 0)."""
    cdf = delta_v_cdfs(situations)
    fig = _figure()
    ax = fig.subplots()
    top = max([float(cdf[k][0].max()) for k in cdf if cdf[k][0].size] + [1.0]) * 1.05
    for name, color, label in (
        ("baseline", BASE_COLOR, "baseline (accident)"),
        ("system", SYSTEM_COLOR, f"with {system} (avoided = 0)"),
    ):
        x, y = cdf[name]
        if x.size:
            # Start at (0, 0) and run on at 1 to the common right edge, so a curve that jumps
            # straight to 1 (all avoided) is still visible.
            ax.step(
                np.r_[0.0, x, top],
                np.r_[0.0, y, 1.0],
                where="post",
                color=color,
                label=label,
                lw=1.8,
            )
    ax.set_xlabel("delta-v per vehicle [km/h]")
    ax.set_ylabel("cumulative share of vehicles")
    ax.set_ylim(0, 1.02)
    ax.set_xlim(0, top)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", frameon=False)
    return fig


def figure_avoided_by_family(by_family: Mapping[str, Mapping[str, float]]) -> Figure:
    """Share of situations avoided per scenario family, with k/n on each bar."""
    fams = sorted(by_family)
    fig = _figure(max(4.0, 1.2 * len(fams) + 2.0), 3.6)
    ax = fig.subplots()
    share = [
        100.0 * by_family[f]["avoided_share"] if by_family[f]["collisions"] else 0.0 for f in fams
    ]
    bars = ax.bar(fams, share, color=SYSTEM_COLOR)
    for b, f in zip(bars, fams, strict=True):
        d = by_family[f]
        ax.annotate(
            f"{int(d['avoided'])}/{int(d['collisions'])}",
            (b.get_x() + b.get_width() / 2, b.get_height()),
            ha="center",
            va="bottom",
            xytext=(0, 2),
            textcoords="offset points",
        )
    ax.set_ylabel("situations avoided [%]")
    ax.set_ylim(0, 110)
    ax.set_xlabel("scenario family")
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def figure_sweep(variants: Sequence[Mapping[str, Any]]) -> Figure | None:
    """Delta-v reduction [%] over each swept parameter (one panel per parameter), or None."""
    names = sorted({k for v in variants for k in v.get("params", {}) if k != "seed"})
    if not variants or not names:
        return None
    fig = _figure(3.2 * len(names) + 0.5, 3.2)
    axes = np.atleast_1d(fig.subplots(1, len(names), sharey=True))
    for ax, name in zip(axes, names, strict=True):
        xs = [v["params"].get(name) for v in variants]
        ys = [v["effectivity"]["reduction_pct"] for v in variants]
        ax.scatter(
            xs, [np.nan if y is None else y for y in ys], s=12, color=SYSTEM_COLOR, alpha=0.7
        )
        ax.set_xlabel(name)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("mean delta-v reduction [%]")
    return fig


def save_figure(fig: Figure, out_dir: Path, name: str) -> str:
    """Write ``name.png`` and ``name.svg`` (atomically) and return the SVG markup for inlining."""
    out_dir = Path(out_dir)
    # A fixed hash salt makes the SVG ids deterministic (reproducible files) and per-figure unique.
    with rc_context({"svg.hashsalt": name, "svg.fonttype": "path"}):
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=120)
        svg = io.BytesIO()
        fig.savefig(svg, format="svg", metadata={"Date": None})
    write_atomic(out_dir / f"{name}.png", png.getvalue())
    text = svg.getvalue().decode()
    write_atomic(out_dir / f"{name}.svg", text)
    return text[text.index("<svg") :]


# --- HTML -------------------------------------------------------------------------------------------
#
# One escape path: every value that reaches the page goes through :func:`esc`
# (crashviz.core.htmltext). Text is escaped there; only :class:`Markup` (HTML this module wrote
# itself) passes unchanged. Case titles and
# ids, sweep variant and parameter names, error messages and paths are therefore text wherever
# they are put, and a cell cannot be forgotten: :func:`_table` escapes every head and body cell.


DASH = Markup("&ndash;")


def _fmt(x: Any, digits: int = 1) -> Markup:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return DASH
    if isinstance(x, float):
        return Markup(f"{x:.{digits}f}")
    return esc(x)


def _table(head: Sequence[Any], rows: Sequence[Sequence[Any]], cls: str = "") -> Markup:
    h = "".join(f"<th>{esc(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows)
    return Markup(
        f'<table class="{esc(cls)}"><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>'
    )


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1000px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em}h2{margin-top:1.8em;border-bottom:1px solid #ddd;padding-bottom:.2em}
table{border-collapse:collapse;margin:.8em 0}th,td{padding:.25em .7em;border-bottom:1px solid #e4e4e4;
text-align:right}th:first-child,td:first-child{text-align:left}thead th{background:#f4f4f4}
.note{color:#555;font-size:.92em}figure{margin:1em 0}figure svg{max-width:100%;height:auto}
figcaption{color:#444;font-size:.92em}code{background:#f4f4f4;padding:0 .25em}
.assume dt{font-weight:600;margin-top:.6em}.assume dd{margin-left:1.2em}
table.cases{width:100%}table.cases td,table.cases th{text-align:left}
ul.findings li{margin:.3em 0}
table.sens td:nth-child(2),table.sens th:nth-child(2){text-align:left;white-space:nowrap}
table.src td:last-child,table.src th:last-child{text-align:left}
"""


# --- the systems of a study, as the registry names them ----------------------------------------
#
# The report takes every system name and label from crashviz.sim.systems and the study's
# summary["systems"], so a study that runs more systems (the FCW) gets their columns and labels
# without a change here. Registry labels read "<system> in <vehicle>" ("CMS in vehicle 1"); the
# prose and the per-vehicle table name the system once when the labels share it.


def study_systems(summary: Mapping[str, Any]) -> list[str]:
    """The active systems the study ran (baseline left out), in the study's order; the paper's
    three when the summary predates ``systems``."""
    names = summary.get("systems", systems.DEFAULT_STUDY)
    return [n for n in names if systems.get(n).active]


def family_systems(names: Sequence[str]) -> dict[str, list[str]]:
    """Active ``names`` grouped by system family, families in order of first appearance."""
    return {
        fam: [n for n in names if systems.get(n).family == fam]
        for fam in systems.families(list(names))
    }


def headline_systems(summary: Mapping[str, Any]) -> list[str]:
    """The systems of the headline ``effectivity``: the study's first family (as the study
    computes it, falling back to the paper's CMS as it does)."""
    return next(iter(family_systems(study_systems(summary)).values()), list(SYSTEMS))


def _label_parts(name: str) -> tuple[str, str]:
    """("CMS", "vehicle 1") from the registry label "CMS in vehicle 1"; (label, "") for a label
    without a place."""
    what, _, where = systems.get(name).label.partition(" in ")
    return what, where


def _system_word(names: Sequence[str]) -> str:
    """The one system name that ``names`` share ("CMS"), or "system" when they differ."""
    whats = {_label_parts(n)[0] for n in names}
    return whats.pop() if len(whats) == 1 else "system"


def _shared_system(names: Sequence[str]) -> str | None:
    """The system name of ``names`` when all their labels name it and a place ("CMS" for cms-1
    and cms-2), else None: then each label is written whole."""
    parts = [_label_parts(n) for n in names]
    whats = {w for w, _ in parts}
    return whats.pop() if len(whats) == 1 and all(where for _, where in parts) else None


def _labels_phrase(names: Sequence[str]) -> str:
    """The labels of ``names`` as prose, the system named once when they share it: "CMS in
    vehicle 1 and in vehicle 2"."""
    if not names:
        return "no system"
    shared = _shared_system(names)
    if shared is not None:
        return f"{shared} " + " and ".join(f"in {_label_parts(n)[1]}" for n in names)
    return " and ".join(systems.get(n).label for n in names)


def _findings(summary: Mapping[str, Any]) -> str:
    """Key findings in the paper's own terms, and how far the sensitivity error reaches into them."""
    e = summary["effectivity"]
    m = e["mean_delta_v_kmh"]
    s = summary["sensitivity"]
    items = [
        f"The {esc(_system_word(headline_systems(summary)))} avoided {esc(e['avoided'])} of "
        f"{esc(e['collisions'])} situations and reduced the mean delta-v "
        f"from {_fmt(m['baseline'])} km/h to {_fmt(m['system_incl_avoided'])} km/h including avoided "
        f"situations as 0 ({_fmt(e['reduction_pct'], 0)} %), or {_fmt(m['system_excl_avoided'])} km/h over the "
        f"{esc(e['collisions'] - e['avoided'])} remaining collisions, {esc(e['sliding_remaining'])} of which slide "
        "(paper: 20 of 32, 31.8 to 8.8 km/h, 72 %, 22.9 km/h, 4 of 10).",
    ]
    ci = e.get("ci95") or {}
    if ci.get("avoided_share"):
        lo, hi = ci["avoided_share"]
        r = ci.get("reduction_pct") or [None, None]
        items.append(
            f"With {esc(ci['accidents'])} accidents the numbers are uncertain: the 95 % bootstrap "
            f"interval of the avoided share is {_fmt(100 * lo, 0)}-{_fmt(100 * hi, 0)} % and of the "
            f"reduction {_fmt(r[0], 0)}-{_fmt(r[1], 0)} % (resampling accidents)."
        )
    u = summary.get("poi_uncertainty") or {}
    if u.get("full") and u.get("sliding"):
        items.append(
            "Where in the overlap the POI lies matters: over POIs drawn from the overlap and planes "
            f"{esc(u.get('method', {}).get('contact_plane', ''))}, each vehicle's 5-95 % "
            f"delta-v range is {_fmt(u['full']['mean_width_kmh'])} km/h wide on average in full "
            f"impacts (max {_fmt(u['full']['max_width_kmh'])}) and {_fmt(u['sliding']['mean_width_kmh'])} "
            f"km/h in sliding impacts (max {_fmt(u['sliding']['max_width_kmh'])}); read the "
            "remaining system delta-v against this spread."
        )
    if s["full"]["cases"] or s["sliding"]["cases"]:
        items.append(
            "The manual-vs-rule comparison below is over the study's manual-contact cases; on the "
            "shipped library their manual POIs are synthetic perturbations of the rule, so it "
            "measures that perturbation, not the rule's error, and is not comparable to the "
            "paper's Fig. 6."
        )
    cas = e.get("casualties", {})
    red = [v["reduction_pct"] for v in cas.values() if v.get("reduction_pct") is not None]
    if red:
        items.append(
            f"Expected MAIS3+ injured occupants fall by {_fmt(min(red), 0)}-{_fmt(max(red), 0)} % depending on "
            f"the injury-risk curve ({len(cas)} curves, table below)."
        )
    return Markup("<ul class='findings'>" + "".join(f"<li>{x}</li>" for x in items) + "</ul>")


# The page is a sequence of sections, each a function returning its lines (joined with "\n" by
# render_html), so a section can be read, tested and changed on its own, and one that has
# nothing to show returns no lines instead of leaving an empty heading.


def _page_head() -> list[str]:
    """Doctype, title and the inline stylesheet (the page needs no other file)."""
    return [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
        "<title>crashviz study report</title>",
        f"<style>{_CSS}</style></head><body>",
    ]


def _header(summary: Mapping[str, Any]) -> list[str]:
    """Title, what was run, and why the paper column is orientation only."""
    return [
        "<h1>Effectivity and sensitivity study</h1>",
        f"<p class='note'>{esc(summary['cases'])} cases, {esc(summary['situations'])} system situations "
        f"({esc(_labels_phrase(headline_systems(summary)))} for each case), "
        f"{esc(summary.get('runs', '?'))} simulation runs"
        f"{' in ' + str(len(summary['sweep'])) + ' sweep variants' if summary.get('sweep') else ''}. "
        "The paper's numbers are from 32 CEDATU accidents reconstructed in PC-Crash; the cases here "
        "are different, so the paper column is for orientation, not a target.</p>",
    ]


def _ci(e: Mapping[str, Any], key: str, scale: float = 1.0, digits: int = 1) -> Markup:
    """A bootstrap interval of ``effectivity.ci95`` as "lo-hi", or a dash."""
    v = (e.get("ci95") or {}).get(key)
    if not v:
        return DASH
    return Markup(f"{_fmt(scale * v[0], digits)}&ndash;{_fmt(scale * v[1], digits)}")


def _headline(e: Mapping[str, Any]) -> list[str]:
    """The headline effectivity numbers with their bootstrap intervals, next to the paper's."""
    m = e["mean_delta_v_kmh"]
    ci = e.get("ci95") or {}
    share = e["avoided"] / e["collisions"] if e["collisions"] else float("nan")
    return [
        "<h2>Effectivity (nominal system)</h2>",
        _table(
            ["metric", "this study", "95 % interval", "paper"],
            [
                [
                    "situations avoided",
                    f"{e['avoided']} of {e['collisions']} ({_fmt(100 * share, 0)} %)",
                    Markup(f"{_ci(e, 'avoided_share', 100.0, 0)} %"),
                    PAPER["avoided"],
                ],
                [
                    "mean delta-v, baseline [km/h]",
                    _fmt(m["baseline"]),
                    _ci(e, "mean_delta_v_kmh_baseline"),
                    _fmt(PAPER["baseline"]),
                ],
                [
                    "mean delta-v, system incl. avoided as 0 [km/h]",
                    _fmt(m["system_incl_avoided"]),
                    _ci(e, "mean_delta_v_kmh_system_incl_avoided"),
                    _fmt(PAPER["system_incl_avoided"]),
                ],
                [
                    "mean delta-v, system excl. avoided [km/h]",
                    _fmt(m["system_excl_avoided"]),
                    _ci(e, "mean_delta_v_kmh_system_excl_avoided"),
                    _fmt(PAPER["system_excl_avoided"]),
                ],
                [
                    "reduction of mean delta-v [%]",
                    _fmt(e["reduction_pct"]),
                    _ci(e, "reduction_pct"),
                    _fmt(PAPER["reduction_pct"], 0),
                ],
                [
                    "remaining collisions that slide",
                    f"{e['sliding_remaining']} of {e['collisions'] - e['avoided']}",
                    DASH,
                    PAPER["sliding_remaining"],
                ],
                [
                    "remaining contacts without impulse (grazes)",
                    f"{e.get('separating_remaining', 0)} of {e['collisions'] - e['avoided']}",
                    DASH,
                    DASH,
                ],
                [
                    f"near misses (closer than {_fmt(e.get('clearance_margin_m', 0.0), 2)} m), "
                    "counted as collisions",
                    e.get("near_miss_remaining", 0),
                    DASH,
                    DASH,
                ],
                *[[*r[:2], DASH, *r[2:]] for r in _total_rows(e)],
            ],
        ),
        "<p class='note'>95 % intervals: percentile bootstrap over accidents "
        f"({esc(ci.get('resamples', '?'))} resamples, seed {esc(ci.get('seed', '?'))}); an accident's "
        "situations are resampled together, since they share one crash.</p>",
        *_per_accident(e),
        "<p class='note'>Delta-v above is the first impact's, as in the paper. The rows marked "
        "<em>all impacts</em> use each vehicle's total delta-v (the vector sum over the first "
        "impact and the secondary impacts of the post-crash phase); they depend on the post-crash "
        "assumptions (wheel states, obstacles).</p>",
    ]


def _per_accident(e: Mapping[str, Any]) -> list[str]:
    """Counts per accident: avoided by the system in each vehicle, in either, in both."""
    a = e.get("per_accident") or {}
    if not a.get("accidents"):
        return []
    names = list(a.get("systems", []))
    rows = [
        [systems.get(n).label if n in systems.names() else n, a["avoided_by"][n]] for n in names
    ]
    rows += [
        ["in either", a["avoided_by_either"]],
        ["in both", a["avoided_by_both"]],
        ["in neither", a["avoided_by_none"]],
    ]
    return [
        f"<p>Per accident ({esc(a['accidents'])} accidents, each giving one situation per system):</p>",
        _table(["accidents avoided by", "count"], rows),
    ]


def _total_rows(e: Mapping[str, Any]) -> list[list[Any]]:
    """Rows for the total delta-v over all impacts, next to the first-impact rows."""
    t = e.get("mean_delta_v_total_kmh") or {}
    if not t:
        return []
    remaining = e["collisions"] - e["avoided"]
    return [
        ["mean delta-v, baseline, all impacts [km/h]", _fmt(t.get("baseline")), DASH],
        [
            "mean delta-v, system incl. avoided as 0, all impacts [km/h]",
            _fmt(t.get("system_incl_avoided")),
            DASH,
        ],
        ["reduction of mean delta-v, all impacts [%]", _fmt(e.get("reduction_total_pct")), DASH],
        [
            "remaining collisions with more than one impact",
            f"{e.get('multi_impact_remaining', 0)} of {remaining}",
            DASH,
        ],
    ]


def _by_system(e: Mapping[str, Any]) -> list[str]:
    """The headline split per equipped vehicle (one row per system of the headline family)."""
    by = e.get("by_system")
    if not by:
        return []
    # "CMS in" | "vehicle 1": the system named once in the head when its runs share it
    shared = _shared_system(list(by))
    return [
        _table(
            [
                "system" if shared is None else f"{shared} in",
                "avoided",
                "sliding remaining",
                "mean delta-v incl. avoided [km/h]",
                "reduction [%]",
            ],
            [
                [
                    systems.get(k).label if shared is None else _label_parts(k)[1],
                    f"{int(v['avoided'])} of {int(v['collisions'])}",
                    int(v["sliding_remaining"]),
                    _fmt(v["mean_delta_v_system_incl_avoided_kmh"]),
                    _fmt(v["reduction_pct"]),
                ]
                for k, v in by.items()
            ],
        )
    ]


def _casualties(e: Mapping[str, Any], system: str) -> list[str]:
    """Expected MAIS3+ injured occupants per injury-risk curve, with the curves' sources."""
    cas = e.get("casualties", {})
    if not cas:
        return []
    return [
        "<h3>Expected MAIS3+ injured occupants</h3>",
        "<p class='note'>One occupant per vehicle, summed over the situations; an avoided "
        "situation contributes 0. Curves are logistic in delta-v [mph]; the side/rear terms of "
        "Malliaris &ldquo;One&rdquo; use each vehicle's principal direction of force. The NHTSA "
        "report has no side-impact curve, and junction crashes are mostly side impacts, so the "
        "spread between curves is part of the answer.</p>",
        _table(
            ["curve", "baseline", f"with {system}", "reduction [%]", "source"],
            [
                [
                    CURVES[k].label,
                    _fmt(v["baseline"], 2),
                    _fmt(v["system"], 2),
                    _fmt(v["reduction_pct"]),
                    CURVES[k].source,
                ]
                for k, v in cas.items()
            ],
            cls="src",
        ),
    ]


def _effectivity_figures(figures: Mapping[str, str], system: str) -> list[str]:
    """The delta-v CDF and the avoided share per scenario family, where drawn."""
    return [
        f"<figure>{figures[name]}<figcaption>{caption}</figcaption></figure>"
        for name, caption in (
            (
                "delta_v_cdf",
                f"Delta-v per vehicle, baseline vs with {esc(system)} (avoided situations at 0).",
            ),
            (
                "avoided_by_family",
                "Share of situations avoided per scenario family (k/n on the bars).",
            ),
        )
        if name in figures
    ]


def _effectivity_by_family(summary: Mapping[str, Any]) -> list[str]:
    """One row per system family (CMS, FCW, ...), each over its own situations and paired with
    the same baselines; only a study of more than one family has ``effectivity_by_family``."""
    by = summary.get("effectivity_by_family")
    if not by:
        return []
    fams = family_systems(study_systems(summary))
    rows = []
    for fam, v in by.items():
        m = v["mean_delta_v_kmh"]
        rows.append(
            [
                _labels_phrase(fams[fam]) if fam in fams else fam,
                f"{v['avoided']} of {v['collisions']}",
                _fmt(m["baseline"]),
                _fmt(m["system_incl_avoided"]),
                _fmt(m["system_excl_avoided"]),
                _fmt(v["reduction_pct"]),
            ]
        )
    headline = _labels_phrase(headline_systems(summary))
    return [
        "<h2>Effectivity by system</h2>",
        "<p class='note'>Each system family over its own situations (one per equipped vehicle "
        "and case), paired with the same baselines; the numbers above are those of the "
        f"{esc(headline)}.</p>",
        _table(
            [
                "system",
                "avoided",
                "mean delta-v, baseline [km/h]",
                "system incl. avoided as 0 [km/h]",
                "system excl. avoided [km/h]",
                "reduction [%]",
            ],
            rows,
        ),
    ]


def _sensitivity(s: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    """Manual vs geometric POI/CP per impact type, next to the paper's, and its Fig. 6."""
    parts = [
        "<h2>Manual POI/CP vs the geometric rule</h2>",
        "<p>For each case with a manually placed POI/CP, delta-v with the manual placement "
        "(reference) vs with the geometric rule (test) at the same collision configuration. The "
        "split follows the manual reconstruction's impact type; the deviation is per vehicle. "
        "<strong>On the shipped library the manual POIs are synthetic</strong>: the rule's POI "
        "moved 0.1-0.6 m in a random direction, its plane turned up to 8 deg. The rows below then "
        "measure that perturbation, not the error of the rule against real reconstructions, "
        "which is what the paper's Fig. 6 measures; the paper's numbers are not shown beside "
        "them for that reason (paper, 16 reconstructed CEDATU cases: mean deviation 2.13 km/h "
        "full, 9.56 km/h sliding). The POI-uncertainty section is the measure to use.</p>",
        _table(
            [
                "impact type",
                "source",
                "cases",
                "mean POI distance [m]",
                "mean |delta-v dev.| [km/h]",
                "max |delta-v dev.| [km/h]",
            ],
            [
                [
                    split,
                    "this study",
                    s[split]["cases"],
                    *(_fmt(s[split][k], 2) for k in _SENS_KEYS),
                ]
                for split in ("full", "sliding")
            ],
            cls="sens",
        ),
    ]
    if "sensitivity" in figures:
        parts.append(
            f"<figure>{figures['sensitivity']}<figcaption>In the layout of the paper's Fig. 6: "
            "change of delta-v against the distance between the manual and the geometric POI, per "
            "case and vehicle (filled: vehicle 1, open: vehicle 2). On the library the manual POIs "
            "are synthetic perturbations of the rule.</figcaption></figure>"
        )
    return parts


def _poi_uncertainty(summary: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    """The spread of delta-v over POIs and planes drawn in the overlap, per impact type and case."""
    u = summary.get("poi_uncertainty")
    if not u:
        return []
    meth = u.get("method", {})
    parts = [
        "<h2>POI uncertainty</h2>",
        f"<p>For every case: {esc(meth.get('samples_per_case', '?'))} POIs drawn "
        f"{esc(meth.get('poi', ''))}, contact planes {esc(meth.get('contact_plane', ''))} (seed "
        f"{esc(meth.get('seed', '?'))}), each run through the impact model with the case's "
        "restitution and friction. Per impact type (the rule's): the width of each vehicle's "
        "5-95 % delta-v range and the share of draws whose impact type differs from the rule's.</p>",
        _table(
            [
                "impact type",
                "cases",
                "mean width [km/h]",
                "max width [km/h]",
                "mean share of draws changing type",
            ],
            [
                [
                    k,
                    u[k]["cases"],
                    _fmt(u[k]["mean_width_kmh"]),
                    _fmt(u[k]["max_width_kmh"]),
                    _fmt(u[k]["mean_type_changed_share"], 2),
                ]
                for k in ("full", "sliding")
            ],
        ),
    ]
    if "poi_uncertainty" in figures:
        parts.append(
            f"<figure>{figures['poi_uncertainty']}<figcaption>Per case and vehicle: 5-95 % range of "
            "delta-v over the draws (line), median (dot), the geometric rule's value (cross); "
            "colour: the rule's impact type.</figcaption></figure>"
        )
    return parts


def _clearance(summary: Mapping[str, Any]) -> list[str]:
    """Every avoided (or nearly avoided) situation with its closest approach."""
    c = summary.get("clearance")
    if not c or not c.get("avoided"):
        return []
    margin = c.get("margin_m", 0.0)
    rows = [
        [
            r["case_id"],
            systems.get(r["system"]).label if r["system"] in systems.names() else r["system"],
            _fmt(None if r["min_clearance_m"] is None else 1000.0 * r["min_clearance_m"], 0),
            "near miss: counted as collision" if r["near_miss"] else "avoided",
        ]
        for r in c["avoided"]
    ]
    return [
        "<h2>Clearance of the avoided situations</h2>",
        f"<p>The smallest gap between the two outlines (plain rectangles) over each run the system "
        f"did not collide in, closest first. Runs closer than the clearance margin "
        f"({_fmt(margin, 2)} m, <code>--clearance-margin</code>) count as collisions.</p>",
        _table(["case", "system", "min. clearance [mm]", "counted as"], rows, cls="cases"),
    ]


_SWEEP_ROWS = 200
"""Variants listed in the sweep table; summary.json has all of them."""


def _sweep(summary: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    """Reduction per sweep variant (figure and the first variants as a table), if swept."""
    sweep = summary.get("sweep")
    if not sweep:
        return []
    parts = ["<h2>Parameter sweep</h2>"]
    if "sweep" in figures:
        parts.append(
            f"<figure>{figures['sweep']}<figcaption>Reduction of mean delta-v per variant over each swept parameter.</figcaption></figure>"
        )
    names = sorted({k for v in sweep for k in v["params"] if k != "seed"})
    rows = []
    for v in sweep[:_SWEEP_ROWS]:
        ev = v["effectivity"]
        rows.append(
            [
                v["variant"],
                *[_fmt(v["params"].get(n), 3) for n in names],
                f"{ev['avoided']} of {ev['collisions']}",
                _fmt(ev["mean_delta_v_kmh"]["baseline"]),
                _fmt(ev["mean_delta_v_kmh"]["system_incl_avoided"]),
                _fmt(ev["reduction_pct"]),
            ]
        )
    parts.append(
        _table(
            ["variant", *names, "avoided", "baseline [km/h]", "system [km/h]", "reduction [%]"],
            rows,
        )
    )
    if len(sweep) > _SWEEP_ROWS:
        parts.append(
            f"<p class='note'>First {_SWEEP_ROWS} of {len(sweep)} variants; all are in summary.json.</p>"
        )
    return parts


def _cases(case_rows: Sequence[Sequence[Any]], names: Sequence[str]) -> list[str]:
    """One row per case: baseline delta-v and the outcome of each system run (``names``, one
    column each, as :func:`write_report` builds the rows)."""
    words = " or ".join(_system_word(f) for f in family_systems(names).values()) or "system"
    return [
        "<h2>Cases</h2>",
        "<p class='note'>Delta-v of vehicle 1 / vehicle 2; trigger = time the "
        f"{esc(words)} fired on the case time axis (first contact of the reconstructed accident "
        "is at 5 s or later).</p>",
        _table(
            ["case", "family", "baseline delta-v [km/h]", *(systems.get(n).label for n in names)],
            case_rows,
            cls="cases",
        ),
    ]


def _assumptions(items: Sequence[tuple[str, str]]) -> list[str]:
    """The modelling assumptions as a definition list, closing the page."""
    return [
        "<h2>Assumptions</h2>",
        "<p class='note'>A round-robin comparison of assessment tools found that the TTC "
        "definition, the brake model and the POI rule cause most of the spread between tools, so "
        "they are stated here in full.</p><dl class='assume'>",
        *(f"<dt>{esc(term)}</dt><dd>{esc(text)}</dd>" for term, text in items),
        "</dl></body></html>",
    ]


_VALIDATION_VARIANTS = {
    "barrier": (
        (
            "brach_critical",
            "(a) re-run with the analysts' fitted parameters: impulse ratio = published % of "
            "Brach's critical ratio",
        ),
        (
            "prediction",
            f"(b) prediction with crashviz's own friction limit: friction {PREDICTION_FRICTION:g}, "
            "the published impulse ratio not read",
        ),
        ("ks_critical", "impulse ratio = published % of the Kudlich-Slibar critical ratio"),
    ),
    "vehicle": (
        (
            "critical_ratio",
            "(a) re-run with the analysts' fitted parameters: friction = |published critical "
            "impulse ratio| (sliding)",
        ),
        (
            "prediction",
            f"(b) prediction with crashviz's own friction limit: friction {PREDICTION_FRICTION:g}, "
            "the published impulse ratio not read",
        ),
        ("full", "full impact (Kudlich-Slibar)"),
        ("geometric_full", "geometric POI/plane on the undeformed outlines, full impact"),
        ("geometric_critical_ratio", "geometric POI/plane, Brach's critical ratio there"),
    ),
}


def _validation(rows: Sequence[Mapping[str, Any]] | None) -> list[str]:
    """The impact model against 25 published crash-test analyses (``crashviz validation``)."""
    if not rows:
        return []
    summ = validation_summary([dict(r) for r in rows])
    table = []
    for kind, variants in _VALIDATION_VARIANTS.items():
        for key, text in variants:
            st = summ.get(kind, {}).get(key)
            if not st:
                continue
            dv, dw = st["delta_v_kmh"], st["yaw_rate_change_deg_s"]
            table.append(
                [
                    "IIHS barrier (measured)"
                    if kind == "barrier"
                    else "NHTSA car-to-car (analysts')",
                    text,
                    dv["n"],
                    Markup(f"{_fmt(dv['mean_abs'])} / {_fmt(dv['max_abs'])}"),
                    Markup(f"{_fmt(dw['mean_abs'], 0)} / {_fmt(dw['max_abs'], 0)}"),
                ]
            )
    per_test = []
    for r in rows:
        if r["kind"] == "barrier":
            pub, dev = r["published"], r["deviation"]["brach_critical"]
            per_test.append(
                [
                    r["test"],
                    "barrier",
                    _fmt(pub["delta_v_hypot_kmh"]),
                    _fmt(dev["delta_v_kmh"]),
                    _fmt(pub["yaw_rate_change_deg_s"], 0),
                    _fmt(dev["yaw_rate_change_deg_s"], 0),
                ]
            )
        else:
            pv = r["published"]["vehicles"]
            dev = r["deviation"]["critical_ratio"]["vehicles"]
            for i in (0, 1):
                per_test.append(
                    [
                        f"{r['test']} v{i + 1}",
                        "vehicle",
                        _fmt(pv[i]["delta_v_kmh"]),
                        _fmt(dev[i]["delta_v_kmh"]),
                        _fmt(pv[i]["yaw_rate_change_deg_s"], 0),
                        _fmt(dev[i]["yaw_rate_change_deg_s"], 0),
                    ]
                )
    return [
        "<h2>Validation against real crash tests</h2>",
        "<p>Independent of this study's cases: the impact model on 21 IIHS small-overlap barrier "
        "tests with <em>measured</em> delta-v (Beauchamp et al., SAE 2019-01-0418) and four NHTSA "
        "oblique car-to-car tests whose published numbers are the analysts' planar impact-mechanics "
        "results (Rose, Fenton, Beauchamp, SAE 2006-01-0908), with the published inputs "
        "(<code>crashviz validation</code>; conventions in docs/validation.md). Deviation = "
        "crashviz - published, magnitudes.</p>",
        _table(
            [
                "tests",
                "crashviz run",
                "n",
                "|dev. delta-v| mean / max [km/h]",
                "|dev. yaw-rate change| mean / max [deg/s]",
            ],
            table,
        ),  # fmt: skip
        "<p class='note'>Per test (barrier: Brach critical-ratio variant against the measured "
        "hypot(dvx, dvy); NHTSA: the critical-ratio variant):</p>",
        _table(
            [
                "test",
                "kind",
                "published delta-v [km/h]",
                "deviation [km/h]",
                "published yaw-rate change [deg/s]",
                "deviation [deg/s]",
            ],
            per_test,
        ),  # fmt: skip
    ]


def render_html(
    summary: Mapping[str, Any],
    *,
    figures: Mapping[str, str],
    case_rows: Sequence[Sequence[Any]],
    assumptions: Sequence[tuple[str, str]],
    validation: Sequence[Mapping[str, Any]] | None = None,
) -> str:
    """The report page: headline tables next to the paper's numbers, figures, per-case table,
    assumptions. ``figures``: name -> inline SVG markup (drawn by this module); ``case_rows``
    and ``assumptions``: cells and texts, escaped as text unless they are :class:`Markup`."""
    e = summary["effectivity"]
    system = _system_word(headline_systems(summary))
    sections = (
        _page_head(),
        _header(summary),
        [_findings(summary)],
        _headline(e),
        _by_system(e),
        _casualties(e, system),
        _effectivity_figures(figures, system),
        _effectivity_by_family(summary),
        _poi_uncertainty(summary, figures),
        _clearance(summary),
        _sensitivity(summary["sensitivity"], figures),
        _sweep(summary, figures),
        _validation(validation),
        _cases(case_rows, study_systems(summary)),
        _assumptions(assumptions),
    )
    return "\n".join(part for section in sections for part in section)


# --- the whole report ---------------------------------------------------------------------------


def _outcome(row: Mapping[str, Any] | None) -> Markup | str:
    if row is None:
        return DASH
    if row.get("error"):
        return Markup(f"<span title='{esc(row['error'])}'>failed</span>")
    trig = row.get("trigger_time")
    t = (
        f" (trigger {trig:.2f} s)"
        if isinstance(trig, int | float)
        else " (no trigger)"
        if row["system"] != "baseline"
        else ""
    )
    if not row.get("collision"):
        return "avoided" + t
    if row.get("separating"):
        return "graze, no impulse" + t
    dv = "/".join(
        _fmt(ms_to_kmh(row[k]) if row.get(k) is not None else None)
        for k in ("delta_v_1", "delta_v_2")
    )
    return Markup(f"{dv} km/h{', sliding' if row.get('sliding') else ''}{esc(t)}")


_COUNT_WORDS = ("no", "one", "two", "three", "four", "five", "six")


def assumptions(
    parameters: Mapping[str, Any], names: Sequence[str] = systems.DEFAULT_STUDY
) -> list[tuple[str, Markup]]:
    """The modelling assumptions stated in the report, with the nominal parameter values and the
    study's systems ``names`` (the texts are HTML written here; the values in them go through
    :func:`_fmt` / :func:`esc`)."""
    p = parameters
    active = [n for n in names if systems.get(n).active]
    n_sits = _COUNT_WORDS[len(active)] if len(active) < len(_COUNT_WORDS) else str(len(active))
    labels = ", ".join(esc(systems.get(n).label) for n in active)
    cms, sen = p.get("cms", {}), p.get("sensor", {})
    items = [
        (
            "TTC definition",
            "Time until the two vehicle outlines (rectangles, paper Fig. 2) first touch when each moves "
            "on with its current CoG velocity and heading held constant (paper: &ldquo;constant velocity "
            "and velocity direction of both vehicles&rdquo;); computed in closed form by a swept "
            "separating-axis test. An object must be detected by the sensor to count. The CMS triggers "
            f"when TTC &lt; {_fmt(cms.get('ttc_threshold'), 2)} s.",
        ),
        (
            "Brake model",
            f"After the trigger: latency {_fmt(cms.get('latency'), 2)} s with no brake force, then a linear "
            f"build-up over the lag time {_fmt(cms.get('lag'), 2)} s to the full deceleration "
            f"{_fmt(cms.get('deceleration'), 1)} m/s&sup2; (limited by road friction &mu; g), held to "
            "standstill; the vehicle stays on its reconstructed path. The paper gives 1.8 s and 8 m/s&sup2; "
            "but no latency or lag; ours are cited in crashviz/sim/cms.py.",
        ),
        (
            "POI and contact plane rule",
            "Sensitivity study: the reconstruction's manual POI/CP (reference) vs the geometric rule "
            "(test) at the same collision configuration. Effectivity study: always the geometric rule "
            f"(the manual placement does not exist for a changed collision), applied after "
            f"{_fmt(1000 * p.get('collision', {}).get('penetration_time', PENETRATION_TIME), 0)} ms of penetration past first contact: POI = "
            "centroid of the outline overlap (eqs 26-28), contact plane through the outline crossings.",
        ),
        (
            "Sensor",
            f"{esc(sen.get('rays', '?'))} rays over {_fmt(sen.get('opening_deg'), 0)}&deg;, range "
            f"{_fmt(sen.get('range'), 0)} m (Ibeo ScaLa as in the paper); closest hit only, so buildings and "
            "parked vehicles occlude.",
        ),
        (
            "Every system parameter",
            "; ".join(f"{comp}.{name} = {text}" for comp, name, text in parameter_rows())
            + " (defaults; a case's [simulation] table, a sweep or a flag can change them).",
        ),
        (
            "Impact model",
            "Momentum-based full/sliding impact (paper eqs 5-25), restitution and inter-vehicle friction "
            "from the reconstruction (paper, Limitations).",
        ),
        (
            "Delta-v of a situation",
            "Per vehicle, the magnitude of the CoG velocity change in the impact. A situation's value is "
            "the mean of its two vehicles (both vehicles counted); the means in the table are over "
            "situations. Avoided situations count 0 in &ldquo;incl. avoided&rdquo;.",
        ),
        (
            "Situations",
            f"Each case gives {n_sits} situation{'' if len(active) == 1 else 's'} ({labels}), "
            "each compared with the same baseline, as in the paper. Situations whose baseline does "
            "not collide (possible after case variations) are not counted as accidents.",
        ),
    ]
    return [(term, Markup(text)) for term, text in items]


def write_report(
    out_dir: str | Path,
    summary: Mapping[str, Any],
    rows: Sequence[Mapping[str, Any]],
    cases: Sequence[Any],
) -> dict[str, str]:
    """Figures (``figures/*.png`` and ``*.svg``) and ``report.html`` of a study; returns the
    figure names and their SVG paths."""
    out = Path(out_dir)
    fig_dir = out / "figures"
    # the figures show the headline systems, the ones the headline effectivity is over
    headline = headline_systems(summary)
    sits = pair_situations(rows, variant="nominal", systems=headline)
    pts = sensitivity_points(rows)
    svgs = {
        "sensitivity": save_figure(figure_sensitivity(pts), fig_dir, "fig6_sensitivity"),
        "delta_v_cdf": save_figure(
            figure_delta_v_cdf(sits, _system_word(headline)), fig_dir, "delta_v_cdf"
        ),
        "avoided_by_family": save_figure(
            figure_avoided_by_family(summary["effectivity"]["by_family"]),
            fig_dir,
            "avoided_by_family",
        ),
    }
    per_case = (summary.get("poi_uncertainty") or {}).get("per_case")
    if per_case:
        svgs["poi_uncertainty"] = save_figure(
            figure_poi_uncertainty(per_case), fig_dir, "poi_uncertainty"
        )
    if summary.get("sweep"):
        f = figure_sweep(summary["sweep"])
        if f is not None:
            svgs["sweep"] = save_figure(f, fig_dir, "sweep_reduction")
    by = {
        (r.get("case_id"), r.get("system")): r for r in rows if r and r.get("variant") == "nominal"
    }
    names = study_systems(summary)
    case_rows = []
    for c in sorted(cases, key=lambda c: c.id):
        b = by.get((c.id, "baseline"))
        bdv = (
            "/".join(
                _fmt(ms_to_kmh(b[k]) if b.get(k) is not None else None)
                for k in ("delta_v_1", "delta_v_2")
            )
            if b and b.get("collision")
            else _outcome(b)
        )
        case_rows.append(
            [
                Markup(f"<span title='{esc(c.title)}'>{esc(c.id)}</span>"),
                c.family,
                bdv,
                *(_outcome(by.get((c.id, n))) for n in names),
            ]
        )
    page = render_html(
        summary,
        figures=svgs,
        case_rows=case_rows,
        assumptions=assumptions(summary.get("parameters", {}), names),
        validation=run_validation(),
    )
    write_atomic(out / "report.html", page)
    return {k: str(fig_dir / k) for k in svgs}


def parameter_rows(params: params_schema.SimParams | None = None) -> list[tuple[str, str, str]]:
    """(component, parameter name, "value - description") rows for the report's assumptions."""
    rows = []
    for comp, values in params_schema.nominal(params).items():
        cls = next((c for c in params_schema.components() if c.component == comp), None)
        fields = {f.name: f for f in params_schema.parameters(cls)} if cls is not None else {}
        for name, value in values.items():
            text = (
                params_schema.description(fields[name])
                if name in fields
                else "penetration time [s]"
            )
            shown = "none" if value is None else (f"{value:g}" if isinstance(value, float | int)
                                                   else str(value))  # fmt: skip
            rows.append((comp, name, f"{shown} - {text}"))
    return rows
