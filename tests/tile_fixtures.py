"""A small fitted model of the room and a bitwise comparison of grids, for the tests of tile
queries, their backends and their tile store."""

from __future__ import annotations

import numpy as np

from gpom.core.mapper import GPOccupancyMap
from scenes import room_scans

FAST = dict(quadrature_points=2, max_points=60, n_restarts=0, free_spacing=0.6, optimize=False)
BOUNDS = (-4.0, -4.0, 4.0, 4.0)


def fit_room_model():
    scans = room_scans(n_poses=2, n_beams=40, pose_std=(0.05, 0.05, 0.01), range_std=0.02)
    return GPOccupancyMap(**FAST).fit(scans)


def assert_same(a, b):
    for name in ("probability", "variance", "mean", "classes"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
