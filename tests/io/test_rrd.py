"""The Rerun recording of a map, read back with rerun's own RRD reader."""

import numpy as np
import pytest

from gpom.core.grid import OccupancyGrid
from gpom.io.rrd import colour_ramp, write_recording

rr = pytest.importorskip("rerun")
chunk = pytest.importorskip("rerun.chunk")


def _grid(shape, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 1, shape)
    classes = np.where(p >= 0.65, 1, np.where(p <= 0.35, 0, 2)).astype(np.uint8)
    return OccupancyGrid(
        probability=p,
        variance=rng.uniform(0, 3, shape),
        mean=2 * p - 1,
        classes=classes,
        origin=np.arange(1.0, 1.0 + len(shape)),
        resolution=0.5,
        thresholds=(0.35, 0.65),
    )


def _read(path):
    """Entity path -> list of record batches."""
    out = {}
    for ch in chunk.RrdReader(path).stream():
        out.setdefault(str(ch.entity_path), []).append(ch.to_record_batch())
    return out


def _values(batches, column):
    """Every number of ``column`` in its batches, flattened."""
    out = []
    for b in batches:
        arr = b.column(column)
        while hasattr(arr, "flatten"):
            arr = arr.flatten()
        out.append(np.asarray(arr.to_numpy(zero_copy_only=False)))
    return np.concatenate(out)


@pytest.mark.parametrize("dim", [2, 3])
def test_recording_holds_the_map_trajectory_uncertainty_and_scans(tmp_path, dim):
    shape = (6, 5) if dim == 2 else (3, 6, 5)
    grid = _grid(shape)
    trajectory = np.column_stack([np.linspace(0, 3, 8)] * dim)
    covs = np.stack([np.diag(np.arange(1.0, dim + 1)) * 0.01 * (k + 1) for k in range(8)])
    hits = np.random.default_rng(1).uniform(0, 3, (30, dim))
    scans = np.repeat(np.arange(3), 10)
    path = write_recording(
        tmp_path / "map.rrd",
        grid,
        trajectory=trajectory,
        position_covs=covs,
        hits=hits,
        hit_scans=scans,
    )
    assert path.is_file() and not list(tmp_path.glob(".*"))  # moved into place, no leftovers
    data = _read(path)
    centres = _values(data["/world/map/occupied"], "Boxes3D:centers").reshape(-1, 3)
    idx = np.argwhere(grid.classes == 1)[:, ::-1]
    want = np.asarray(grid.origin) + (idx + 0.5) * grid.resolution
    if dim == 2:
        want = np.column_stack([want, np.zeros(len(want))])
    np.testing.assert_allclose(centres, want, atol=1e-6)
    colours = _values(data["/world/map/occupied"], "Boxes3D:colors")
    rgb = colour_ramp(grid.probability[grid.classes == 1]).astype(np.uint32)
    packed = (rgb[:, 0] << 24) | (rgb[:, 1] << 16) | (rgb[:, 2] << 8) | 255  # RGBA
    np.testing.assert_array_equal(colours, packed)  # coloured by probability
    assert "/world/map/occupied_variance" in data and "/world/map/unsure" in data
    sizes = _values(data["/world/pose_uncertainty"], "Ellipsoids3D:half_sizes").reshape(-1, 3)
    np.testing.assert_allclose(
        np.sort(sizes, axis=1)[:, -dim:],
        2 * np.sqrt(0.01 * np.outer(np.arange(1, 9), np.arange(1, dim + 1))),
        rtol=1e-5,
    )
    points = _values(data["/world/scans"], "Points3D:positions").reshape(-1, 3)
    assert len(points) == len(hits)
    np.testing.assert_allclose(points[:, :dim], hits, atol=1e-6)
    assert ("/map/probability" in data) == (dim == 2)


def test_colour_ramp_ends_and_clips():
    np.testing.assert_array_equal(
        colour_ramp([0.0, 1.0, 2.0, -1.0]),
        [[68, 1, 84], [253, 231, 37], [253, 231, 37], [68, 1, 84]],
    )
    assert colour_ramp(np.zeros((2, 3))).shape == (2, 3, 3)


@pytest.mark.parametrize("dim", [2, 3])
def test_semantic_recording_has_a_layer_per_class(tmp_path, dim):
    from gpom.io.rrd import write_semantic_recording
    from gpom.io.semantic import SemanticRaster

    shape = (4, 5) if dim == 2 else (2, 4, 5)
    rng = np.random.default_rng(2)
    label = rng.integers(0, 4, size=shape).astype(np.uint8)  # free, two classes, unsure
    proba = rng.dirichlet(np.ones(3), size=shape).astype(np.float32)
    proba = np.moveaxis(proba, -1, 0)
    raster = SemanticRaster(
        label=label,
        proba=proba,
        variance=np.zeros_like(proba),
        class_ids=np.array([7, 9]),
        class_names=("wall", "door frame"),
        colors=np.array([[200, 10, 10], [10, 10, 200]], dtype=np.uint8),
        origin=np.arange(1.0, 1.0 + dim),
        resolution=0.5,
        thresholds=(0.3, 0.7),
    )
    path = write_semantic_recording(tmp_path / "semantic.rrd", raster, title="run")
    data = _read(path)
    for k, layer in enumerate(("7_wall", "9_door_frame")):
        batches = data[f"/world/semantic/{layer}"]
        centres = _values(batches, "Boxes3D:centers").reshape(-1, 3)
        idx = np.argwhere(label == k + 1)[:, ::-1]
        want = raster.origin + (idx + 0.5) * raster.resolution
        if dim == 2:
            want = np.column_stack([want, np.zeros(len(want))])
        assert len(centres) == (label == k + 1).sum() > 0
        np.testing.assert_allclose(np.sort(centres, axis=0), np.sort(want, axis=0), atol=1e-6)
        r, g, b = (int(v) for v in raster.colors[k])
        assert set(_values(batches, "Boxes3D:colors")) == {(r << 24) | (g << 16) | (b << 8) | 255}
        by_p = _values(data[f"/world/semantic_probability/{layer}"], "Boxes3D:colors")
        rgb = colour_ramp(proba[k + 1][label == k + 1]).astype(np.uint32)
        np.testing.assert_array_equal(
            np.sort(by_p), np.sort((rgb[:, 0] << 24) | (rgb[:, 1] << 16) | (rgb[:, 2] << 8) | 255)
        )
    assert ("/map/semantic" in data) == ("/map/p_7" in data) == (dim == 2)
