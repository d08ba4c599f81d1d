"""The classic maps gpom is compared with, each from the same scans: the log-odds occupancy grid
(:class:`~gpom.baselines.log_odds.OccupancyGridMap`), OctoMap
(:class:`~gpom.baselines.octomap.OctoMapBaseline`, ``gpom[octomap]``) and BGKOctoMap
(:class:`~gpom.baselines.bgk.BGKBaseline`); in 3-D Open3D's TSDF fusion
(:class:`~gpom.baselines.tsdf.TSDFBaseline`, ``gpom[tsdf]``). Semantic maps, from labelled
points: the counting sensor model (:class:`~gpom.baselines.semantic.SemanticCSMBaseline`) and
S-BKI (:class:`~gpom.baselines.semantic.SemanticBKIBaseline`). They import only
:mod:`gpom.core`."""

from gpom.baselines.bgk import BGKBaseline
from gpom.baselines.log_odds import OccupancyGridMap
from gpom.baselines.octomap import OctoMapBaseline
from gpom.baselines.semantic import SemanticBKIBaseline, SemanticCSMBaseline
from gpom.baselines.tsdf import TSDFBaseline

__all__ = [
    "BGKBaseline",
    "OccupancyGridMap",
    "OctoMapBaseline",
    "SemanticBKIBaseline",
    "SemanticCSMBaseline",
    "TSDFBaseline",
]
