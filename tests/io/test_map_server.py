"""map_server / Nav2 files: written trinary maps load, by a re-implementation of the loaders'
logic, to the classes gpom decided; row order, origin, negate and errors."""

from __future__ import annotations

import numpy as np
import pytest

from gpom.core.classifier import Occupancy, classify
from gpom.errors import InputError
from gpom.io.map_server import (
    FREE_PIXEL,
    OCCUPIED_PIXEL,
    UNSURE_PIXEL,
    read_map_server,
    write_map_server,
)

yaml = pytest.importorskip("yaml")


def ros_loader(yaml_path):
    """What ROS map_server (image_loader.cpp) and Nav2 (map_io.cpp) do in trinary mode, written
    out plainly for a single-channel 8-bit PGM: returns the OccupancyGrid data [height, width]
    (row 0 the bottom row of the image), resolution and origin."""
    meta = yaml.safe_load(yaml_path.read_text())
    raw = (yaml_path.parent / meta["image"]).read_bytes()
    fields, pos = [], 0
    while len(fields) < 4:  # P5, width, height, maxval; comments start with '#'
        while raw[pos : pos + 1].isspace():
            pos += 1
        if raw[pos : pos + 1] == b"#":
            pos = raw.index(b"\n", pos) + 1
            continue
        end = pos
        while not raw[end : end + 1].isspace():
            end += 1
        fields.append(raw[pos:end])
        pos = end
    assert fields[0] == b"P5" and int(fields[3]) == 255
    width, height = int(fields[1]), int(fields[2])
    pixels = raw[pos + 1 :]
    assert len(pixels) == width * height
    data = np.zeros((height, width), dtype=int)
    for j in range(height):
        for i in range(width):
            color_avg = pixels[j * width + i]
            if meta["negate"]:
                occ = color_avg / 255.0
            else:
                occ = (255 - color_avg) / 255.0
            if occ > meta["occupied_thresh"]:
                value = 100
            elif occ < meta["free_thresh"]:
                value = 0
            else:
                value = -1
            data[height - j - 1, i] = value  # MAP_IDX(width, i, height - j - 1)
    return data, meta["resolution"], meta["origin"], meta.get("mode", "trinary")


LOADED = {Occupancy.FREE: 0, Occupancy.OCCUPIED: 100, Occupancy.UNSURE: -1}


def test_loaders_read_back_the_probability_thresholds(tmp_path):
    rng = np.random.default_rng(0)
    proba = rng.uniform(size=(7, 11))
    proba[0, :3] = [0.3, 0.7, 0.5]  # the thresholds themselves: free, occupied
    classes = classify(proba, 0.3, 0.7)
    yaml_path, pgm = write_map_server(
        tmp_path / "map.yaml", classes, (-1.5, 2.25), 0.05, comment="P >= 0.7 occupied"
    )
    assert pgm == tmp_path / "map.pgm" and yaml_path.read_text().startswith("# P >= 0.7")
    data, resolution, origin, mode = ros_loader(yaml_path)
    expected = np.where(proba >= 0.7, 100, np.where(proba <= 0.3, 0, -1))
    np.testing.assert_array_equal(data, expected)
    assert resolution == 0.05 and origin == [-1.5, 2.25, 0.0] and mode == "trinary"
    # gpom's own reader agrees with the plain loader
    m = read_map_server(yaml_path)
    np.testing.assert_array_equal(m.data, expected)
    assert m.data.dtype == np.int8 and m.origin == (-1.5, 2.25, 0.0) and m.resolution == 0.05
    assert (m.mode, m.negate, m.occupied_thresh, m.free_thresh) == ("trinary", 0, 0.65, 0.196)
    for code, value in LOADED.items():
        assert np.all(m.data[classes == code] == value)


def test_image_rows_top_is_the_largest_y(tmp_path):
    classes = np.full((3, 2), Occupancy.FREE, dtype=np.int8)
    classes[0, 0] = Occupancy.OCCUPIED  # lowest y, lowest x: the image's bottom-left pixel
    classes[2, 1] = Occupancy.UNSURE  # highest y, highest x: the image's top-right pixel
    write_map_server(tmp_path / "m.yaml", classes, (0.0, 0.0), 1.0)
    m = read_map_server(tmp_path / "m.yaml")
    assert m.pixels.shape == (3, 2)
    assert m.pixels[2, 0] == OCCUPIED_PIXEL and m.pixels[0, 1] == UNSURE_PIXEL
    assert m.pixels[0, 0] == FREE_PIXEL
    header = (tmp_path / "m.pgm").read_bytes()[:40]
    assert header.startswith(b"P5\n") and b"\n2 3\n255\n" in header


def test_negate_and_other_modes_follow_nav2(tmp_path):
    (tmp_path / "hand.pgm").write_bytes(
        b"P5\n# made by hand\n4 1\n255\n" + bytes([0, 100, 205, 254])
    )
    base = "image: hand.pgm\nresolution: 0.1\norigin: [1.0, 2.0, 0.0]\n"
    thresholds = "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    (tmp_path / "a.yaml").write_text(base + thresholds + "negate: 0\n")
    (tmp_path / "b.yaml").write_text(base + thresholds + "negate: 1\n")
    (tmp_path / "c.yaml").write_text(base + thresholds + "negate: 0\nmode: scale\n")
    assert read_map_server(tmp_path / "a.yaml").data.tolist() == [[100, -1, -1, 0]]
    assert read_map_server(tmp_path / "b.yaml").data.tolist() == [[0, -1, 100, 100]]
    # scale: between the thresholds, rint((occ - free_thresh) / (thresholds' gap) * 100)
    scaled = [int(np.rint(((255 - v) / 255 - 0.196) / (0.65 - 0.196) * 100)) for v in (100, 205)]
    assert read_map_server(tmp_path / "c.yaml").data.tolist() == [[100, *scaled, 0]]


def test_errors(tmp_path):
    with pytest.raises(InputError, match="expected classes"):
        write_map_server(tmp_path / "m.yaml", np.zeros(3), (0, 0), 0.1)
    with pytest.raises(InputError, match="Occupancy codes"):
        write_map_server(tmp_path / "m.yaml", np.full((2, 2), 7), (0, 0), 0.1)
    write_map_server(tmp_path / "m.yaml", np.zeros((2, 2), dtype=np.int8), (0, 0), 0.1)
    (tmp_path / "m.pgm").write_bytes((tmp_path / "m.pgm").read_bytes()[:-1])
    with pytest.raises(InputError, match="PGM data truncated: 3 of 4 pixels"):
        read_map_server(tmp_path / "m.yaml")
    (tmp_path / "n.yaml").write_text("image: m.pgm\nresolution: 0.1\n")
    with pytest.raises(InputError, match="key 'origin' is missing"):
        read_map_server(tmp_path / "n.yaml")
