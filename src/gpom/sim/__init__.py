"""Simulated worlds and a simulated 2D laser range finder (the scenes of ``docs/benchmarks.md``)."""

from gpom.sim.floorplans import floor_plan
from gpom.sim.laser import (
    DENSE,
    REGIMES,
    SPARSE,
    TWO_PLATFORM_REGIMES,
    SensingRegime,
    cast_rays,
    poses_along,
    simulate_scans,
)
from gpom.sim.streets import street, town
from gpom.sim.worlds import World, two_platform

__all__ = [
    "DENSE",
    "REGIMES",
    "SPARSE",
    "TWO_PLATFORM_REGIMES",
    "SensingRegime",
    "World",
    "cast_rays",
    "floor_plan",
    "poses_along",
    "simulate_scans",
    "street",
    "town",
    "two_platform",
]
