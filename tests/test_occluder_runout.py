"""The run-out against a non-convex obstacle (issue 23, item 6): a car driving into the inner
corner of an L-shaped building must hit it, not drive through it.

These tests need ``crashviz.sim.runout`` to use :func:`crashviz.model.contact.overlap_polygon` and
:func:`crashviz.model.contact.contact_polygon` for vehicle-obstacle pairs; with the convex functions
(separating axes, and clipping by the obstacle's edges as if it were convex) the overlap of the
car and the L finds no contact and the car ends up inside the building. The reference for the
overlap is shapely.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from crashviz.model.vehicle import Vehicle
from crashviz.sim.runout import WheelSetting, run_out

L_SHAPE = np.array([[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]], dtype=float)
FAR = np.array([1e4, 1e4, 0.0, 0.0, 0.0, 0.0])  # a second vehicle far away, at rest


def car(name: str = "a") -> Vehicle:
    return Vehicle(
        name=name, mass=1500.0, yaw_inertia=2500.0, length=4.5, width=1.8, wheelbase=2.7,
        cog_to_front=2.2,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("start", "heading", "orbit"),
    [
        ((11.0, 11.0), math.radians(225.0), 1),  # along the diagonal into the inner corner
        ((11.0, 11.0), math.radians(225.0), -1),  # the same building, clockwise
        ((14.0, 7.0), math.radians(180.0), 1),  # along the notch, into the vertical arm
        ((9.0, 12.5), math.radians(240.0), 1),  # obliquely, nearer the vertical arm
    ],
)
def test_car_into_the_inner_corner_of_an_l_hits_it(start, heading, orbit):
    building = L_SHAPE[::orbit].copy()
    v0 = 10.0
    state = np.stack(
        [[start[0], start[1], heading, v0 * math.cos(heading), v0 * math.sin(heading), 0.0], FAR]
    )
    vehicles = (car(), car("far"))
    a0 = shapely.Polygon(vehicles[0].outline(*state[0, :3]))
    assert a0.distance(shapely.Polygon(building)) > 0.5  # it starts clear of the building
    ro = run_out(
        vehicles, state, 0.0,
        wheels=(WheelSetting.uniform("rolling"), WheelSetting.uniform("locked")),
        road_friction=0.8, restitution=0.1, friction=0.3, penetration_time=0.03,
        obstacles=(building,), limit=6.0, in_contact=False, record=True,
    )  # fmt: skip
    hits = [i for i in ro.impacts if i.kind == "obstacle"]
    assert hits, "no impact with the L-shaped building"
    assert all(i.obstacle == 0 and i.vehicles == (0,) for i in hits)
    first = hits[0]
    # the POI lies in the building's overlap with the car (within the penetration depth)
    assert shapely.Polygon(building).buffer(0.5).contains(shapely.Point(first.poi))
    # it never ends up inside the building: at rest, and at every recorded pose, the overlap is
    # about the penetration of an impact at most (the rear swinging in after a glancing impact
    # adds a little before its own impact)
    pen = max(i.overlap_area for i in hits) + 1e-6
    wall = shapely.Polygon(building)
    rest = shapely.Polygon(vehicles[0].outline(*ro.rest[0]))
    assert rest.intersection(wall).area <= pen
    assert ro.pose is not None
    worst = max(
        shapely.Polygon(vehicles[0].outline(*pose)).intersection(wall).area
        for pose in ro.pose[:, 0]
    )
    assert worst <= 2.0 * pen
