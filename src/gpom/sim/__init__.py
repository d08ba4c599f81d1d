"""Simulated worlds and a simulated 2D laser range finder (the scenes of ``docs/benchmarks.md``),
with semantic truth and the labels a segmentation network would give (:mod:`gpom.sim.labels`)."""

from gpom.sim.floorplans import FLOORPLAN_CLASSES, FLOORPLAN_CONFUSION, floor_plan
from gpom.sim.labels import FAMILIES, boundary_beams, noisy_labels, swap_probabilities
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
from gpom.sim.streets import STREET_CLASSES, STREET_CONFUSION, street, town
from gpom.sim.worlds import YARD_CLASSES, YARD_CONFUSION, World, two_platform

__all__ = [
    "DENSE",
    "FAMILIES",
    "FLOORPLAN_CLASSES",
    "FLOORPLAN_CONFUSION",
    "REGIMES",
    "SPARSE",
    "STREET_CLASSES",
    "STREET_CONFUSION",
    "TWO_PLATFORM_REGIMES",
    "YARD_CLASSES",
    "YARD_CONFUSION",
    "SensingRegime",
    "World",
    "boundary_beams",
    "cast_rays",
    "floor_plan",
    "noisy_labels",
    "poses_along",
    "simulate_scans",
    "street",
    "swap_probabilities",
    "town",
    "two_platform",
]
