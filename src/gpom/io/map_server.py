"""ROS ``map_server`` / Nav2 map files: ``map.yaml`` + ``map.pgm``, written and read back.

The loaders' semantics (ROS 1 ``map_server/src/image_loader.cpp``, Nav2
``nav2_map_server/src/map_io.cpp``): a pixel of value ``v`` has shade ``p = v / 255``; its
occupancy is ``occ = 1 - p`` (``negate: 0``) or ``p`` (``negate: 1``). In ``mode: trinary``
``occ > occupied_thresh`` gives 100 (occupied), ``occ < free_thresh`` gives 0 (free), anything
else -1 (unknown); both comparisons are strict. Image row 0 is the top of the map (the largest
y); the map's cell ``(0, 0)`` is the lower-left pixel, whose lower-left corner is at ``origin =
[x, y, yaw]``.

gpom writes the pixels ``map_saver`` writes: occupied 0, free 254, unsure 205, with
``negate: 0``, ``occupied_thresh: 0.65`` and ``free_thresh: 0.196`` (also ``map_saver``'s), so the
three pixels load as ``occ`` = 1.0 -> 100, 0.0039 -> 0 and 0.19608 -> -1. Which cells are
occupied, free or unsure was decided by gpom's own probability thresholds (recorded in a comment
of the YAML file); the YAML thresholds only let the loaders read the three pixels back.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gpom.core.classifier import Occupancy
from gpom.errors import GpomError, InputError
from gpom.utils.files import write_bytes, write_text

__all__ = [
    "FREE_PIXEL",
    "OCCUPIED_PIXEL",
    "UNSURE_PIXEL",
    "MapServerMap",
    "read_map_server",
    "write_map_server",
]

OCCUPIED_PIXEL = 0
FREE_PIXEL = 254
UNSURE_PIXEL = 205
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196

_REQUIRED = ("image", "resolution", "origin", "occupied_thresh", "free_thresh", "negate")


@dataclass(frozen=True)
class MapServerMap:
    """A map as the map_server loaders give it (``nav_msgs/OccupancyGrid``).

    ``data`` is ``[height, width]`` int8: 100 occupied, 0 free, -1 unknown (in ``trinary``
    mode), row 0 the lowest y (the message's row-major layout); ``origin`` ``[x, y, yaw]``.
    """

    data: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    mode: str
    negate: int
    occupied_thresh: float
    free_thresh: float
    image: Path
    pixels: np.ndarray  # the image as stored, [height, width] uint8, row 0 the top


def _format(value: float) -> str:
    return repr(float(value))


def write_map_server(
    path: str | Path,
    classes: np.ndarray,
    origin: np.ndarray | tuple[float, float],
    resolution: float,
    *,
    comment: str | None = None,
) -> tuple[Path, Path]:
    """Write a trinary map_server map: ``path`` (YAML) and the PGM beside it (same stem).

    Parameters
    ----------
    path : the YAML file to write (e.g. ``out/map.yaml``); the image is ``out/map.pgm``.
    classes : ``[ny, nx]`` :class:`~gpom.core.classifier.Occupancy` codes, row 0 the lowest y (as
        :class:`~gpom.core.grid.OccupancyGrid` holds them).
    origin : world position ``[2]`` of the lower-left corner of cell ``[0, 0]``.
    resolution : cell size [m].
    comment : a line written as a YAML comment (e.g. the probability thresholds used).

    Returns
    -------
    (yaml path, pgm path) : both written atomically, the image first.
    """
    path = Path(path)
    classes = np.asarray(classes)
    if classes.ndim != 2 or classes.size == 0:
        raise InputError(f"write_map_server: expected classes [ny, nx], got shape {classes.shape}")
    known = np.isin(classes, [int(c) for c in Occupancy])
    if not known.all():
        raise InputError(
            f"write_map_server: classes must be Occupancy codes 0, 1, 2; got {classes[~known][0]}"
        )
    if not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"write_map_server: resolution must be > 0, got {resolution}")
    x0, y0 = (float(v) for v in np.asarray(origin, dtype=float)[:2])
    pixels = np.full(classes.shape, UNSURE_PIXEL, dtype=np.uint8)
    pixels[classes == Occupancy.FREE] = FREE_PIXEL
    pixels[classes == Occupancy.OCCUPIED] = OCCUPIED_PIXEL
    pixels = pixels[::-1]  # image row 0 is the top of the map
    ny, nx = pixels.shape
    header = f"P5\n# CREATOR: gpom {_format(resolution)} m/pix\n{nx} {ny}\n255\n".encode("ascii")
    pgm = path.with_suffix(".pgm")
    write_bytes(pgm, header + np.ascontiguousarray(pixels).tobytes())
    lines = [
        f"image: {pgm.name}",
        "mode: trinary",
        f"resolution: {_format(resolution)}",
        f"origin: [{_format(x0)}, {_format(y0)}, 0.0]",
        "negate: 0",
        f"occupied_thresh: {OCCUPIED_THRESH}",
        f"free_thresh: {FREE_THRESH}",
    ]
    if comment:
        lines.insert(0, f"# {comment}")
    write_text(path, "\n".join(lines) + "\n")
    return path, pgm


def _read_pgm(path: Path) -> np.ndarray:
    """An 8-bit PGM (binary ``P5`` or text ``P2``) as ``[height, width]`` uint8, row 0 the top."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the map image ({exc.strerror})") from None
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(raw) and raw[pos : pos + 1].isspace():
            pos += 1
        if raw[pos : pos + 1] == b"#":
            end = raw.find(b"\n", pos)
            pos = len(raw) if end < 0 else end + 1
            continue
        start = pos
        while pos < len(raw) and not raw[pos : pos + 1].isspace() and raw[pos : pos + 1] != b"#":
            pos += 1
        if start == pos:
            raise InputError(f"{path}: truncated PGM header")
        tokens.append(raw[start:pos])
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise InputError(f"{path}: not a PGM image (magic {magic!r}; expected P5 or P2)")
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise InputError(f"{path}: PGM header: width, height, maxval must be integers") from None
    if width <= 0 or height <= 0 or not 0 < maxval <= 255:
        raise InputError(
            f"{path}: PGM header: need width, height > 0 and maxval 1..255, got "
            f"{width} {height} {maxval}"
        )
    if magic == b"P5":
        data = raw[pos + 1 : pos + 1 + width * height]
        if len(data) != width * height:
            raise InputError(f"{path}: PGM data truncated: {len(data)} of {width * height} pixels")
        values = np.frombuffer(data, dtype=np.uint8)
    else:
        values = np.array(raw[pos:].split()[: width * height], dtype=np.int64)
        if values.size != width * height:
            raise InputError(f"{path}: PGM data truncated: {values.size} of {width * height}")
    # scale to 0..255 as image libraries do for maxval < 255
    values = np.rint(values.astype(float) * 255.0 / maxval).astype(np.uint8)
    return values.reshape(height, width)


def read_map_server(path: str | Path) -> MapServerMap:
    """Load a map_server / Nav2 map YAML and its PGM image as their loaders do.

    ``trinary``, ``scale`` and ``raw`` modes follow Nav2's ``loadMapFromFile`` (PGM images
    carry no alpha channel). Only PGM images are read.
    """
    try:
        import yaml
    except ImportError:
        raise GpomError("reading map YAML files needs PyYAML: pip install pyyaml") from None
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a mapping of map_server keys")
    for key in _REQUIRED:
        if key not in doc:
            raise InputError(f"{path}: key {key!r} is missing")
    mode = str(doc.get("mode", "trinary"))
    if mode not in ("trinary", "scale", "raw"):
        raise InputError(f"{path}: key 'mode': expected trinary, scale or raw, got {mode!r}")
    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise InputError(f"{path}: key 'origin': expected [x, y, yaw], got {origin!r}")
    try:
        resolution = float(doc["resolution"])
        occ_th, free_th = float(doc["occupied_thresh"]), float(doc["free_thresh"])
        negate = int(doc["negate"])
        origin = tuple(float(v) for v in origin)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: a key has the wrong type ({exc})") from None
    image = Path(str(doc["image"]))
    if not image.is_absolute():
        image = path.parent / image
    pixels = _read_pgm(image)
    shade = pixels.astype(float) / 255.0
    occ = shade if negate else 1.0 - shade
    if mode == "trinary":
        data = np.where(occ > occ_th, 100, np.where(occ < free_th, 0, -1))
    elif mode == "scale":
        ratio = np.rint((occ - free_th) / (occ_th - free_th) * 100.0)
        data = np.where(occ > occ_th, 100, np.where(occ < free_th, 0, ratio))
    else:
        value = np.round(shade * 255.0)
        data = np.where((value >= 0) & (value <= 100), value, -1)
    return MapServerMap(
        data=data.astype(np.int8)[::-1].copy(),
        resolution=resolution,
        origin=origin,
        mode=mode,
        negate=negate,
        occupied_thresh=occ_th,
        free_thresh=free_th,
        image=image,
        pixels=pixels,
    )
