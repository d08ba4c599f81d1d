"""Public data sets, read from installed packages (nothing is downloaded).

``killian``: the MIT Killian Court log (Mike Bosse and John Leonard; 2D laser on a wheeled robot,
a 1.9 km path around MIT), as the g2o file that the PyPI
package ``rtb-data`` ships (``pip install gpom[data]``). 3,873 ``VERTEX_SE2`` poses (the
loop-closed trajectory), 3,872 sequential odometry edges and 1,115 loop closures, one
``ROBOTLASER1`` scan per vertex: 180 beams, 1 degree apart from -90 degrees, 50 m maximum range
(no-return readings are written as 50-51.2 m), accuracy field 0.1 m.
"""

from __future__ import annotations

import logging
from importlib import resources
from pathlib import Path

from gpom.errors import GpomError, InputError
from gpom.io.g2o import read_g2o
from gpom.io.log import Log

__all__ = ["killian", "killian_path"]

logger = logging.getLogger(__name__)


def killian_path() -> Path:
    """Path of ``killian.g2o.zip`` inside the installed ``rtb-data`` package."""
    try:
        root = resources.files("rtbdata")
    except ModuleNotFoundError:
        raise GpomError(
            "the Killian Court data set comes from the 'rtb-data' package: pip install gpom[data]"
        ) from None
    path = Path(str(root.joinpath("data", "killian.g2o.zip")))
    if not path.is_file():
        raise GpomError(f"rtb-data is installed but has no {path.name} (at {path})")
    return path


def killian(max_scans: int | None = None, stride: int = 1) -> Log:
    """The MIT Killian Court log with its pose graph.

    Parameters
    ----------
    max_scans : keep at most this many scans (after ``stride``); None keeps all.
    stride : keep every ``stride``-th scan.

    Returns
    -------
    Log : the scans (at the file's loop-closed poses, zero covariance), the full pose graph
        (``graph``; every vertex and edge, whatever the selection) and ``scan_vertex`` mapping each
        kept scan to its vertex. Dead reckoning: :func:`gpom.poses.graph_dead_reckoning`;
        optimised poses with marginal covariances: :func:`gpom.poses.optimize_pose_graph`.
    """
    if stride < 1:
        raise InputError(f"killian: stride must be >= 1, got {stride}")
    if max_scans is not None and max_scans < 1:
        raise InputError(f"killian: max_scans must be >= 1 or None, got {max_scans}")
    log = read_g2o(killian_path())
    if stride > 1 or max_scans is not None:
        log = log.subset(slice(None, None, stride)).subset(slice(0, max_scans))
    return log
