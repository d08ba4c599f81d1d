"""Exploration driven by the map's uncertainty: frontiers, information gains, path costs and the
next best view, on any 2-D map raster (the GP map's :class:`~gpom.core.grid.OccupancyGrid`, the
log-odds grid, a probability array); the closed loop in the 2-D simulator (:func:`explore`), its
scores against the world's truth (:func:`score_run`) and its files (:func:`run_explore`, which
``gpom explore`` calls); ``docs/explore.md`` gives the definitions."""

from gpom.explore.frontiers import Frontier, frontier_mask, frontiers
from gpom.explore.gain import (
    GainSurface,
    beam_cells,
    beam_information,
    information_surface,
    scan_information,
    variance_floor,
    variance_reduction,
)

# the closed loop builds on the functions above
from gpom.explore.loop import (
    POLICIES,
    ExploreConfig,
    ExploreRun,
    Policy,
    explore,
    odometry_covariance,
)
from gpom.explore.metrics import MapScores, score_run
from gpom.explore.outputs import run_explore
from gpom.explore.planning import (
    CandidateTable,
    NextBestView,
    Path,
    PathCosts,
    next_best_view,
    path_costs,
    plan_path,
    traversable_mask,
)
from gpom.explore.raster import FREE_THRESHOLD, OCCUPIED_THRESHOLD, MapRaster, as_raster

__all__ = [
    "FREE_THRESHOLD",
    "OCCUPIED_THRESHOLD",
    "POLICIES",
    "CandidateTable",
    "ExploreConfig",
    "ExploreRun",
    "Frontier",
    "GainSurface",
    "MapRaster",
    "MapScores",
    "NextBestView",
    "Path",
    "PathCosts",
    "Policy",
    "as_raster",
    "beam_cells",
    "beam_information",
    "explore",
    "frontier_mask",
    "frontiers",
    "information_surface",
    "next_best_view",
    "odometry_covariance",
    "path_costs",
    "plan_path",
    "run_explore",
    "scan_information",
    "score_run",
    "traversable_mask",
    "variance_floor",
    "variance_reduction",
]
