"""Log readers: one per format, one return type (:class:`Log`), chosen by :func:`read_log`.

- ``g2o`` (:func:`read_g2o`): 2D g2o pose graph with ``ROBOTLASER1`` scans
- ``carmen`` (:func:`read_carmen`): CARMEN log (``FLASER``, ``RLASER``, ``ROBOTLASER1``,
  ``ODOM``)
- ``rosbag`` (:func:`read_rosbag`): ROS 1 ``.bag`` or ROS 2 bag (``LaserScan`` or
  ``PointCloud2``, + 2-D or 6-DoF poses)
- ``pcd`` (:func:`read_pcd_folder`): 3-D point clouds, a ``.pcd`` file or a folder of them
  (``VIEWPOINT`` the sensor's pose)
- ``clouds`` (:func:`read_cloud_folder`): 3-D scans in the sensor's frame with a poses file:
  KITTI odometry (``velodyne/*.bin``, ``calib.txt``), or ``.bin``/``.pcd`` scans beside
  ``poses.txt``
- ``depth`` (:func:`read_depth_folder`): depth-camera frames (16-bit PNGs; ``gpom[depth]``) with
  their poses and intrinsics: 7-Scenes, TUM RGB-D or ScanNet's export

Text formats may be plain, gzip or zip (holding one log) files; they are read as streams.

Scans may carry class labels (``Scan.labels``, ``Scan.label_probabilities``): a PCD or
``PointCloud2`` ``label`` field, SemanticKITTI's ``labels/*.label`` and ``probabilities/*.npy``
beside ``clouds`` scans, CARMEN ``LABELS`` messages. :func:`read_class_file` reads the classes'
names and colours (:class:`~gpom.io.classes.ClassTable`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from gpom.errors import InputError
from gpom.io._text import GZIP_MAGIC, ZIP_MAGIC, open_text, text_lines
from gpom.io.carmen import read_carmen, write_carmen
from gpom.io.classes import ClassTable, read_class_file
from gpom.io.clouds import read_cloud_folder, scan_folder
from gpom.io.depth import depth_layout, read_depth_folder
from gpom.io.g2o import read_g2o, write_g2o
from gpom.io.log import Edge, Log, PoseGraph
from gpom.io.pcd import read_pcd, read_pcd_folder
from gpom.io.rosbag import read_rosbag

__all__ = [
    "READERS",
    "ClassTable",
    "Edge",
    "Log",
    "PoseGraph",
    "guess_format",
    "read_carmen",
    "read_class_file",
    "read_cloud_folder",
    "read_depth_folder",
    "read_g2o",
    "read_log",
    "read_pcd",
    "read_pcd_folder",
    "read_rosbag",
    "write_carmen",
    "write_g2o",
]

READERS: dict[str, Callable[..., Log]] = {
    "g2o": read_g2o,
    "carmen": read_carmen,
    "rosbag": read_rosbag,
    "pcd": read_pcd_folder,
    "clouds": read_cloud_folder,
    "depth": read_depth_folder,
}
"""Format name -> reader. Every reader takes the path first and returns a :class:`Log`."""

_G2O_TAGS = {"VERTEX_SE2", "EDGE_SE2"}
_CARMEN_TAGS = {"FLASER", "RLASER", "ODOM", "PARAM", "TRUEPOS", "SYNC"}
_ROSBAG1_MAGIC = b"#ROSBAG V2.0"
_SQLITE_MAGIC = b"SQLite format 3\x00"
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_PCD_MAGIC = (b"# .PCD", b"VERSION")
_SNIFF_LINES = 1000


def guess_format(path: str | Path) -> str:
    """The format of the log at ``path`` (a key of :data:`READERS`), judged by its content.

    A directory with ``metadata.yaml``, a ROS 1 bag, a ``.db3`` or ``.mcap`` file is ``rosbag``;
    a directory with ``velodyne/`` or ``poses.txt`` (or a KITTI sequence with its
    ``poses/NN.txt``) is ``clouds``; a directory of depth frames (7-Scenes' ``*.depth.png``,
    TUM's ``depth.txt``, ScanNet's ``depth/`` and ``pose/``: :func:`gpom.io.depth.depth_layout`)
    is ``depth``; a PCD file (its header) or another directory of ``.pcd``
    files is ``pcd``; a text file (plain,
    gzip or zip) is ``g2o`` if its first lines hold ``VERTEX_SE2`` or ``EDGE_SE2``, ``carmen``
    if they hold CARMEN messages.
    """
    path = Path(path)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "rosbag"
        if depth_layout(path) is not None:
            return "depth"
        if scan_folder(path) is not None:
            kitti = path.parent.parent / "poses" / f"{path.name}.txt"
            if (path / "velodyne").is_dir() or (path / "poses.txt").is_file() or kitti.is_file():
                return "clouds"
        if any(p.suffix.lower() == ".pcd" for p in path.iterdir()):
            return "pcd"
        raise InputError(
            f"{path}: a directory, but neither a ROS 2 bag (no metadata.yaml), scans with a "
            "poses file (poses.txt, velodyne/), depth frames (frame-N.depth.png, depth.txt, "
            "depth/ and pose/) nor PCD scans"
        )
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with path.open("rb") as fh:
        head = fh.read(16)
    if not head:
        raise InputError(f"{path}: empty file")
    if head.startswith((_ROSBAG1_MAGIC, _SQLITE_MAGIC, _MCAP_MAGIC)):
        return "rosbag"
    if head.startswith(_PCD_MAGIC):
        return "pcd"
    if not head.startswith((ZIP_MAGIC, GZIP_MAGIC)) and b"\x00" in head:
        raise InputError(f"{path}: binary file of unknown format")
    carmen = False
    with open_text(path) as (name, stream):
        for lineno, text in text_lines(name, stream):
            if lineno > _SNIFF_LINES:
                break
            tokens = text.split()
            if not tokens or tokens[0].startswith("#"):
                continue
            tag = tokens[0]
            if tag in _G2O_TAGS:
                return "g2o"
            carmen = carmen or tag in _CARMEN_TAGS or tag.startswith(("ROBOTLASER", "RAWLASER"))
    if carmen:
        return "carmen"
    raise InputError(
        f"{path}: cannot tell the log format from its content; pass format= one of {list(READERS)}"
    )


def read_log(path: str | Path, format: str | None = None, **options: Any) -> Log:
    """Read a log of any supported format.

    Parameters
    ----------
    path : the log file (or ROS 2 bag directory).
    format : a key of :data:`READERS`; None guesses it from the content (:func:`guess_format`).
    **options : passed to the reader (e.g. ``scan_topic=`` for ``rosbag``).
    """
    name = guess_format(path) if format is None else format
    if name not in READERS:
        raise InputError(f"read_log: unknown format {name!r}; known: {list(READERS)}")
    return READERS[name](path, **options)
