"""Exploration driven by the map's uncertainty: frontiers, information gains, path costs and the
next best view, on any 2-D map raster (the GP map's :class:`~gpom.grid.OccupancyGrid`, the
log-odds grid, a probability array); ``docs/explore.md`` gives the definitions."""

from gpom.explore.frontiers import Frontier, frontier_mask, frontiers
from gpom.explore.gain import (
    GainSurface,
    beam_cells,
    beam_information,
    information_surface,
    scan_information,
    variance_reduction,
)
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
    "CandidateTable",
    "Frontier",
    "GainSurface",
    "MapRaster",
    "NextBestView",
    "Path",
    "PathCosts",
    "as_raster",
    "beam_cells",
    "beam_information",
    "frontier_mask",
    "frontiers",
    "information_surface",
    "next_best_view",
    "path_costs",
    "plan_path",
    "scan_information",
    "traversable_mask",
    "variance_reduction",
]
