"""Georeferenced rasters: single-band GeoTIFF files in the map's own metric frame (``tifffile``).

Written with the pure-Python ``tifffile`` package (``pip install gpom[raster]``), uncompressed,
one band, with the three GeoTIFF tags GDAL, QGIS and rasterio read for a local frame:

* ``ModelPixelScaleTag`` ``(resolution, resolution, 0)``;
* ``ModelTiepointTag`` ``(0, 0, 0, x0, y1, 0)``: the upper-left corner of the upper-left pixel
  (TIFF row 0 is the top of the map, the largest y) at world ``(x0, y1)``;
* ``GeoKeyDirectoryTag``: a user-defined model type (a local engineering frame, no earth
  coordinates; GDAL reads it as a ``LOCAL_CS``), pixel-is-area, metres, and a citation.

So a GIS shows the map at its world coordinates in metres; :func:`read_geotiff` reads it back.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gpom.errors import GpomError, InputError
from gpom.utils.files import atomic_path

__all__ = ["Raster", "read_geotiff", "write_geotiff"]

MODEL_PIXEL_SCALE = 33550
MODEL_TIEPOINT = 33922
GEO_KEY_DIRECTORY = 34735
GEO_ASCII_PARAMS = 34737

_USER_DEFINED = 32767
_PIXEL_IS_AREA = 1
_METRE = 9001
CITATION = "gpom map frame (metres)"


def _tifffile():
    try:
        import tifffile
    except ImportError:
        raise GpomError("GeoTIFF rasters need tifffile: pip install 'gpom[raster]'") from None
    return tifffile


@dataclass(frozen=True)
class Raster:
    """A georeferenced raster: ``image [ny, nx]`` with row 0 the lowest y, as in
    :class:`~gpom.core.grid.OccupancyGrid`; ``origin [2]`` its lower-left corner."""

    image: np.ndarray
    origin: np.ndarray
    resolution: float
    description: str | None = None


def write_geotiff(
    path: str | Path,
    image: np.ndarray,
    origin: np.ndarray | tuple[float, float],
    resolution: float,
    description: str | None = None,
) -> Path:
    """Write ``image [ny, nx]`` (row 0 the lowest y) as a GeoTIFF at ``origin`` (the lower-left
    corner, world frame) and ``resolution`` [m]; atomically."""
    tifffile = _tifffile()
    image = np.asarray(image)
    if image.ndim != 2 or image.size == 0:
        raise InputError(f"write_geotiff: expected an image [ny, nx], got shape {image.shape}")
    ny, _ = image.shape
    x0, y0 = (float(v) for v in np.asarray(origin, dtype=float)[:2])
    citation = CITATION + "|"
    keys = [
        (1, 1, 0, 4),  # directory version 1, revision 1.0, 4 keys
        (1024, 0, 1, _USER_DEFINED),  # GTModelTypeGeoKey: user-defined (a local frame)
        (1025, 0, 1, _PIXEL_IS_AREA),  # GTRasterTypeGeoKey
        (1026, GEO_ASCII_PARAMS, len(citation), 0),  # GTCitationGeoKey
        (3076, 0, 1, _METRE),  # ProjLinearUnitsGeoKey
    ]
    extratags = [
        (MODEL_PIXEL_SCALE, "d", 3, (float(resolution), float(resolution), 0.0), True),
        (MODEL_TIEPOINT, "d", 6, (0.0, 0.0, 0.0, x0, y0 + ny * float(resolution), 0.0), True),
        (GEO_KEY_DIRECTORY, "H", 4 * len(keys), [v for k in keys for v in k], True),
        (GEO_ASCII_PARAMS, "s", 0, citation, True),
    ]
    path = Path(path)
    with atomic_path(path) as tmp:
        tifffile.imwrite(
            tmp,
            np.ascontiguousarray(image[::-1]),
            photometric="minisblack",
            description=description,
            metadata=None,
            extratags=extratags,
        )
    return path


def read_geotiff(path: str | Path) -> Raster:
    """Read a single-band GeoTIFF with pixel scale and tie point (as :func:`write_geotiff`
    writes it): the image with row 0 the lowest y, its lower-left corner and its resolution."""
    tifffile = _tifffile()
    try:
        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
            image = page.asarray()
            tags = page.tags
            if MODEL_PIXEL_SCALE not in tags or MODEL_TIEPOINT not in tags:
                raise InputError(f"{path}: not georeferenced (no pixel scale or tie point)")
            sx, sy, _ = tags[MODEL_PIXEL_SCALE].value
            i, j, _, x, y, _ = tags[MODEL_TIEPOINT].value[:6]
            desc = tags["ImageDescription"].value if "ImageDescription" in tags else None
    except (OSError, tifffile.TiffFileError) as exc:
        raise InputError(f"{path}: cannot read the GeoTIFF ({exc})") from None
    if not np.isclose(sx, sy):
        raise InputError(f"{path}: non-square pixels ({sx} x {sy}) are not supported")
    ny = image.shape[0]
    x0 = x - i * sx
    top = y + j * sy
    return Raster(image[::-1].copy(), np.array([x0, top - ny * sy]), float(sx), desc)
