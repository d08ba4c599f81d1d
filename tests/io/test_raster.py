"""GeoTIFF rasters: the image, its corner and resolution round-trip; the GeoTIFF tags say what
GDAL reads (pixel scale, tie point at the upper-left corner, a local metric frame)."""

from __future__ import annotations

import numpy as np
import pytest

from gpom.errors import InputError
from gpom.io.raster import (
    GEO_KEY_DIRECTORY,
    MODEL_PIXEL_SCALE,
    MODEL_TIEPOINT,
    read_geotiff,
    write_geotiff,
)

tifffile = pytest.importorskip("tifffile")


def test_round_trip_and_tags(tmp_path):
    image = np.arange(12, dtype=np.float32).reshape(3, 4)  # row 0 the lowest y
    path = write_geotiff(tmp_path / "p.tif", image, (-2.0, 1.0), 0.25, description="probability")
    r = read_geotiff(path)
    np.testing.assert_array_equal(r.image, image)
    np.testing.assert_array_equal(r.origin, [-2.0, 1.0])
    assert r.resolution == 0.25 and r.description == "probability"
    with tifffile.TiffFile(path) as tif:
        page = tif.pages[0]
        np.testing.assert_array_equal(page.asarray()[0], image[-1])  # TIFF row 0 is the top
        tags = page.tags
        assert tuple(tags[MODEL_PIXEL_SCALE].value) == (0.25, 0.25, 0.0)
        assert tuple(tags[MODEL_TIEPOINT].value) == (0, 0, 0, -2.0, 1.75, 0)  # y1 = 1 + 3 * 0.25
        keys = np.array(tags[GEO_KEY_DIRECTORY].value).reshape(-1, 4)
        assert keys[0].tolist() == [1, 1, 0, 4]
        assert {k[0]: k[3] for k in keys[1:]}[1024] == 32767  # a user-defined (local) model
        assert tif.geotiff_metadata["GTModelTypeGeoKey"] == 32767
        assert tif.geotiff_metadata["GTCitationGeoKey"] == "gpom map frame (metres)"
    assert not list(tmp_path.glob(".*"))


def test_errors(tmp_path):
    with pytest.raises(InputError, match="expected an image"):
        write_geotiff(tmp_path / "x.tif", np.zeros(4), (0, 0), 1.0)
    tifffile.imwrite(tmp_path / "plain.tif", np.zeros((2, 2), np.uint8))
    with pytest.raises(InputError, match="not georeferenced"):
        read_geotiff(tmp_path / "plain.tif")
