"""Semantic rasters and their files: a large 3-D map's voxel blocks give the semantic map of
the same voxels as the dense grid, and their ``semantic.npz``, PLY and figure read back."""

from __future__ import annotations

import numpy as np
import pytest

from gpom.core.grid import BlockGrid
from gpom.core.mapper import GPOccupancyMap
from gpom.core.semantic import SemanticGPMap
from gpom.io.semantic import (
    SEMANTIC_PLY_DTYPE,
    SemanticBlocks,
    load_semantic_npz,
    save_semantic_npz,
    semantic_raster,
    write_semantic_outputs,
)
from gpom.parallel.tile_query import predict_grid

FAST = dict(n_restarts=0, max_points=150)
BOUNDS = (-3.6, -1.3, 0.0, 3.6, 1.3, 2.1)


@pytest.fixture(scope="module")
def maps():
    """A 3-D semantic map of two walls and its raster kept as blocks (and dense)."""
    from core.test_semantic import two_walls_3d

    sem = SemanticGPMap(GPOccupancyMap(**FAST)).fit(two_walls_3d())
    blocks = predict_grid(sem.occupancy_, BOUNDS, 0.3, dense_cells=0)
    assert isinstance(blocks, BlockGrid) and 0 < len(blocks.blocks)
    named = (("wall a", "wall b"), np.array([[200, 0, 0], [0, 0, 200]], dtype=np.uint8))
    return (
        sem,
        semantic_raster(sem, blocks, None, named),
        semantic_raster(sem, blocks.to_dense(), None, named),
        blocks,
    )


def test_blocks_hold_the_dense_raster_s_values(maps):
    sem, sb, dense, grid = maps
    k = sem.n_classes_
    assert isinstance(sb, SemanticBlocks) and sb.shape == grid.shape == dense.shape
    b = grid.block
    assert sb.label.shape == (len(grid.blocks), b, b, b)
    assert sb.proba.shape == sb.variance.shape == (k + 1, len(grid.blocks), b, b, b)
    assert sb.proba.dtype == np.float32 and sb.class_names == ("wall a", "wall b")
    full = sb.to_dense()
    np.testing.assert_array_equal(full.label, dense.label)
    np.testing.assert_allclose(full.proba, dense.proba, rtol=0, atol=1e-6)
    stored = grid.to_dense().classes != 2  # the computed voxels (the rest is the prior)
    assert stored.any() and (~stored).any()
    np.testing.assert_allclose(full.variance[:, stored], dense.variance[:, stored], atol=1e-6)
    assert sb.shares() == pytest.approx(dense.shares())
    # outside the blocks: unsure, the occupancy's prior times the class prior
    assert sb.outside_label == k + 1
    p0 = grid.outside[0]
    np.testing.assert_allclose(sb.outside_proba, [1 - p0, *(p0 * sem.prior_)], atol=1e-12)
    np.testing.assert_allclose(sb.proba.sum(axis=0), 1.0, atol=1e-5)
    np.testing.assert_allclose(sb.proba[1:].sum(axis=0), grid.probability, atol=1e-5)
    # both walls labelled, each its own class
    centres, code, _ = sb.labelled_voxels()
    assert len(code) > 0
    assert np.mean(code[centres[:, 0] > 2.0] == 1) > 0.9
    assert np.mean(code[centres[:, 0] < -2.0] == 2) > 0.9
    for z in range(grid.shape[0]):
        np.testing.assert_array_equal(sb.layer_label(z), dense.label[z])


def test_the_blocks_files_read_back(maps, tmp_path):
    pytest.importorskip("matplotlib")
    _, sb, dense, _ = maps
    files = write_semantic_outputs(tmp_path, sb, ["figures", "ply"], title="walls")
    assert [p.name for p in files] == ["semantic.npz", "semantic.png", "semantic.ply"]
    back = load_semantic_npz(tmp_path / "semantic.npz")
    assert isinstance(back, SemanticBlocks)
    for name in ("blocks", "label", "proba", "variance", "outside_proba", "outside_variance"):
        np.testing.assert_array_equal(getattr(back, name), getattr(sb, name))
    assert back.grid_shape == sb.grid_shape and back.outside_label == sb.outside_label
    assert back.class_names == sb.class_names
    np.testing.assert_array_equal(back.to_dense().label, dense.label)
    # the PLY: the labelled voxels, as the dense raster's
    save_semantic_npz(tmp_path / "dense.npz", dense)
    assert type(load_semantic_npz(tmp_path / "dense.npz")).__name__ == "SemanticRaster"
    (tmp_path / "d").mkdir()
    write_semantic_outputs(tmp_path / "d", dense, ["ply"])

    def vertices(path):
        raw = path.read_bytes()
        end = raw.index(b"end_header\n") + len(b"end_header\n")
        v = np.frombuffer(raw[end:], dtype=SEMANTIC_PLY_DTYPE)
        return v[np.lexsort((v["x"], v["y"], v["z"]))]

    got, want = vertices(tmp_path / "semantic.ply"), vertices(tmp_path / "d" / "semantic.ply")
    assert len(got) == len(want) > 0
    for name in ("x", "y", "z", "label", "red", "green", "blue"):
        np.testing.assert_array_equal(got[name], want[name])
    np.testing.assert_allclose(got["probability"], want["probability"], atol=1e-6)
