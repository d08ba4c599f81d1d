"""The classic maps gpom is compared with, each from the same scans: the log-odds occupancy grid
(:class:`~gpom.baselines.log_odds.OccupancyGridMap`), OctoMap
(:class:`~gpom.baselines.octomap.OctoMapBaseline`, ``gpom[octomap]``) and BGKOctoMap
(:class:`~gpom.baselines.bgk.BGKBaseline`). They import only :mod:`gpom.core`."""

from gpom.baselines.bgk import BGKBaseline
from gpom.baselines.log_odds import OccupancyGridMap
from gpom.baselines.octomap import OctoMapBaseline

__all__ = ["BGKBaseline", "OccupancyGridMap", "OctoMapBaseline"]
