"""OctoMap files written from numpy: the bytes octomap-python writes for the same voxels."""

import numpy as np
import pytest

octomap = pytest.importorskip("octomap")

from gpom.core.grid import OccupancyGrid  # noqa: E402
from gpom.io import octree  # noqa: E402
from gpom.io.octree import CLAMP, octree_bytes, write_octree  # noqa: E402


def _octomaps(tmp_path, centres, log_odds, resolution, clamp=CLAMP):
    """What octomap itself writes: each voxel inserted once, inner nodes updated."""
    tree = octomap.OcTree(resolution)
    tree.setClampingThresMin(clamp)
    tree.setClampingThresMax(1.0 - clamp)
    for c, v in zip(centres.tolist(), log_odds.tolist(), strict=True):
        tree.updateNode(c, float(v), True)
    tree.updateInnerOccupancy()
    ot, bt = tmp_path / "ref.ot", tmp_path / "ref.bt"
    tree.write(str(ot).encode())
    tree.writeBinary(str(bt).encode())
    return ot.read_bytes(), bt.read_bytes()


def test_the_bytes_are_octomaps_for_scattered_voxels_and_pruned_blocks(tmp_path):
    rng = np.random.default_rng(0)
    cube = np.stack(np.meshgrid(*[np.arange(-16, 16)] * 3, indexing="ij"), -1).reshape(-1, 3)
    halves = np.where(cube[:, 0] > 5, 12.0, -12.0)  # clamped both ways: prunes up many levels
    halves[123] = 0.0  # exactly 0: occupied at maximum likelihood
    cases = [((cube + 0.5) * 0.1, halves, 0.1)]
    for n, span, res in ((2, 2, 0.1), (3000, 30, 0.1), (20000, 40, 0.25)):
        cells = np.unique(rng.integers(-span, span, (n, 3)), axis=0)
        cases.append(((cells + 0.5) * res + [0.0, 0.0, -1.0], rng.normal(0, 4, len(cells)), res))
    for centres, log_odds, res in cases:
        assert octree_bytes(centres, log_odds, res, CLAMP) == _octomaps(
            tmp_path, centres, log_odds, res
        )


def test_the_tree_built_a_few_subtrees_at_a_time_is_octomaps(tmp_path, monkeypatch):
    """Subtrees rooted deep (4 voxels a side) in batches of a few voxels: many batches, levels
    above the subtrees that prune across their roots, and a grid's voxels in chunks; the bytes
    are still octomap's."""
    rng = np.random.default_rng(2)
    cube = np.stack(np.meshgrid(*[np.arange(-16, 16)] * 3, indexing="ij"), -1).reshape(-1, 3)
    halves = np.where(cube[:, 0] > 5, 12.0, -12.0)
    cells = np.unique(rng.integers(-30, 30, (3000, 3)), axis=0)
    cases = [((cube + 0.5) * 0.1, halves), ((cells + 0.5) * 0.1, rng.normal(0, 4, len(cells)))]
    monkeypatch.setattr(octree, "SUBTREE_LEVEL", 14)
    monkeypatch.setattr(octree, "BATCH_VOXELS", 50)
    for centres, log_odds in cases:
        want = _octomaps(tmp_path, centres, log_odds, 0.1)
        assert octree_bytes(centres, log_odds, 0.1, CLAMP) == want
        keys = octree._keys(centres, 0.1)
        chunks = [(keys[i : i + 700], log_odds[i : i + 700]) for i in range(0, len(keys), 700)]
        files = octree._octree_files(chunks[::-1], 0.1, CLAMP)  # any order of chunks
        assert tuple(b"".join(bytes(memoryview(p)) for p in parts) for parts in files) == want


def test_write_octree_writes_octomaps_files_on_any_origin(tmp_path, monkeypatch):
    """A grid on OctoMap's lattice or off it (its voxels still one each in OctoMap's) is
    written from numpy; where two voxels would share one of OctoMap's, OctoMap's own insertion
    sums them and writes the files: the files are octomap's either way."""
    rng = np.random.default_rng(1)
    for k, (origin, res) in enumerate((((-1.0, -2.0, 0.0), 0.2), ((-1.03, -2.0, 0.01), 0.19))):
        shape = (6, 7, 8)
        p = rng.uniform(0.01, 0.99, shape)
        grid = OccupancyGrid(
            probability=p,
            variance=np.ones(shape),
            mean=np.zeros(shape),
            classes=np.where(p > 0.7, 1, np.where(p < 0.3, 0, 2)).astype(np.uint8),
            origin=np.array(origin),
            resolution=res,
            thresholds=(0.3, 0.7),
        )
        chunks = list(grid.voxel_chunks((0, 1)))
        centres = np.concatenate([c for c, _, _ in chunks])
        log_odds = octree._log_odds(np.concatenate([q for _, q, _ in chunks]))
        want = _octomaps(tmp_path, centres, log_odds, res)
        for numpy_writer in (True, False):
            with monkeypatch.context() as patch:
                if not numpy_writer:  # as where two voxels share one of OctoMap's
                    patch.setattr(octree, "_octree_files", lambda *args: None)
                out = tmp_path / f"grid{k}{numpy_writer}"
                out.mkdir()
                assert [path.read_bytes() for path in write_octree(out, grid)] == list(want)
    shared = np.array([[0.01, 0.01, 0.01], [0.02, 0.02, 0.02]])  # one voxel of 0.1 m
    assert octree_bytes(shared, np.zeros(2), 0.1, CLAMP) is None
    assert octree_bytes(np.zeros((0, 3)), np.zeros(0), 0.1, CLAMP) is None
