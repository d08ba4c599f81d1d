"""The surface mesh of a 3-D map: marching cubes on a smooth sphere lands on the sphere in world
coordinates (index order, half-voxel offset), closed and facing out; the variance is
interpolated exactly where it is linear; the PLY reads back with numpy alone; the figure is
written; the ``mesh`` output is on by default with scikit-image and refused clearly without."""

from __future__ import annotations

import logging
import sys

import numpy as np
import pytest

from gpom.core.grid import OccupancyGrid, grid_points
from gpom.errors import GpomError, InputError
from gpom.io.mesh import Mesh, surface_mesh, variance_colours, write_mesh_files, write_mesh_ply
from gpom.io.outputs import available_outputs, resolve_outputs, write_outputs

RES = 0.1
CENTRE = np.array([-0.13, 3.27, 1.61])  # off the voxel lattice
RADIUS = 0.8
SOFT = 0.1  # the sigmoid's width [m]
# not a cube, and an origin off zero on every axis: a swapped axis or a missing half voxel shows
BOUNDS = (-1.3, 2.1, 0.4, 1.2, 4.5, 2.7)  # 25 x 24 x 23 voxels


def sphere_grid(thresholds=(0.35, 0.65), variance=None) -> OccupancyGrid:
    pts, shape, origin = grid_points(BOUNDS, RES)
    d = np.linalg.norm(pts - CENTRE, axis=1)
    p = (1.0 / (1.0 + np.exp((d - RADIUS) / SOFT))).reshape(shape)
    var = (0.25 + 0.1 * pts[:, 0]).reshape(shape) if variance is None else variance
    classes = np.where(p >= thresholds[1], 1, np.where(p <= thresholds[0], 0, 2))
    return OccupancyGrid(
        probability=p,
        variance=var,
        mean=np.zeros(shape),
        classes=classes.astype(np.uint8),
        origin=origin,
        resolution=RES,
        thresholds=thresholds,
    )


def level_radius(level: float) -> float:
    """The radius where the sigmoid crosses ``level``."""
    return RADIUS + SOFT * np.log(1.0 / level - 1.0)


def test_grid_layout_is_as_the_mesh_assumes():
    grid = sphere_grid()
    nz, ny, nx = grid.shape
    assert len({nz, ny, nx}) == 3 and np.all(grid.origin != 0)
    centres = grid.cell_centres().reshape(nz, ny, nx, 3)
    np.testing.assert_allclose(centres[2, 3, 4], grid.origin + (np.array([4, 3, 2]) + 0.5) * RES)


def test_the_mesh_of_a_sphere_lies_on_it_closed_and_facing_out():
    pytest.importorskip("skimage")
    grid = sphere_grid()
    mesh = surface_mesh(grid)
    assert mesh.level == 0.65 and not mesh.empty
    r = np.linalg.norm(mesh.vertices - CENTRE, axis=1)
    assert np.all(np.abs(r - RADIUS) < RES)  # within one voxel of the sphere
    # and on the level set itself, far closer than the half-voxel offset (0.087 m on a diagonal)
    assert np.all(np.abs(r - level_radius(0.65)) < 0.02)
    assert mesh.area == pytest.approx(4 * np.pi * level_radius(0.65) ** 2, rel=0.02)
    # closed: every edge in exactly two faces
    f = mesh.faces
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)
    # unit normals out of the occupied ball; faces counter-clockwise seen from outside
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-6)
    assert np.all(np.einsum("ij,ij->i", mesh.normals, mesh.vertices - CENTRE) > 0.9 * r)
    tri = mesh.vertices[f]
    face_normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.einsum("ij,ij->i", face_normal, tri.mean(axis=1) - CENTRE) > 0)
    # another level, another sphere
    r = np.linalg.norm(surface_mesh(grid, level=0.3).vertices - CENTRE, axis=1)
    assert np.all(np.abs(r - level_radius(0.3)) < 0.02)


def test_a_variance_linear_in_x_is_interpolated_exactly_at_the_vertices():
    pytest.importorskip("skimage")
    mesh = surface_mesh(sphere_grid())
    np.testing.assert_allclose(mesh.variance, 0.25 + 0.1 * mesh.vertices[:, 0], atol=1e-9)
    assert mesh.variance_max == pytest.approx(sphere_grid().variance.max())


def _read_ply(path):
    """A binary little-endian PLY of float / uchar properties and int index lists, read with
    numpy alone: ``{element: structured array}`` and the header's lines."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    lines = raw[:end].decode("ascii").splitlines()
    assert lines[:2] == ["ply", "format binary_little_endian 1.0"]
    types = {"float": "<f4", "uchar": "u1", "int": "<i4"}
    elements, at = [], end
    for line in lines:
        words = line.split()
        if words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and words[1] == "list":
            assert words[2:4] == ["uchar", "int"]
            elements[-1][2].extend([(f"{words[4]}_n", "u1"), (words[4], "<i4", (3,))])
        elif words[0] == "property":
            elements[-1][2].append((words[2], types[words[1]]))
    out = {}
    for name, count, fields in elements:
        dtype = np.dtype(fields)
        out[name] = np.frombuffer(raw, dtype=dtype, count=count, offset=at)
        at += count * dtype.itemsize
    assert at == len(raw)  # nothing left over
    return out, lines


def test_the_ply_reads_back(tmp_path):
    pytest.importorskip("skimage")
    mesh = surface_mesh(sphere_grid())
    path = write_mesh_ply(tmp_path / "mesh.ply", mesh)
    data, lines = _read_ply(path)
    assert f"element vertex {len(mesh.vertices)}" in lines
    assert f"element face {len(mesh.faces)}" in lines
    v, f = data["vertex"], data["face"]
    xyz = np.column_stack([v["x"], v["y"], v["z"]])
    np.testing.assert_allclose(xyz, mesh.vertices, atol=1e-5)
    np.testing.assert_allclose(np.column_stack([v["nx"], v["ny"], v["nz"]]), mesh.normals, 1e-6)
    np.testing.assert_allclose(v["variance"], mesh.variance, rtol=1e-6)
    assert np.all(f["vertex_indices_n"] == 3)
    np.testing.assert_array_equal(f["vertex_indices"], mesh.faces)
    # colours: viridis from 0 to the map's largest variance
    rgb = np.column_stack([v["red"], v["green"], v["blue"]])
    np.testing.assert_array_equal(rgb, variance_colours(mesh.variance, mesh.variance_max))
    assert any("viridis from 0 to" in line for line in lines)
    ends = variance_colours([0.0, 1.0, 2.0], 1.0)  # 0 dark violet, the top (and above) yellow
    np.testing.assert_array_equal(ends, [[68, 1, 84], [253, 231, 37], [253, 231, 37]])


def test_the_colours_are_matplotlibs_viridis():
    matplotlib = pytest.importorskip("matplotlib")
    t = np.linspace(0.0, 1.0, 501)
    expected = matplotlib.colormaps["viridis"](t)[:, :3] * 255
    assert np.abs(variance_colours(t * 0.4, 0.4) - expected).max() <= 3.5
    np.testing.assert_array_equal(variance_colours([0.0, -1.0, 2.0], 1.0)[1], [68, 1, 84])


def test_the_figure_is_written(tmp_path):
    pytest.importorskip("skimage")
    pytest.importorskip("matplotlib")
    from gpom.plotting import save_mesh_figure

    mesh = surface_mesh(sphere_grid())
    for name, most in (("all.png", 100_000), ("thinned.png", 500)):
        path = save_mesh_figure(tmp_path / name, mesh, title="sphere", max_faces=most)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["all.png", "thinned.png"]


def test_a_large_mesh_is_drawn_coarser_without_holes():
    pytest.importorskip("skimage")
    from gpom.plotting import coarse_mesh

    mesh = surface_mesh(sphere_grid())
    vertices, faces, variance, side = coarse_mesh(
        mesh.vertices, mesh.faces, mesh.variance, 500, RES
    )
    assert side > RES and 100 < len(faces) <= 500
    r = np.linalg.norm(vertices - CENTRE, axis=1)
    assert np.all(np.abs(r - level_radius(0.65)) < side)
    np.testing.assert_allclose(variance, 0.25 + 0.1 * vertices[:, 0], atol=1e-9)  # means
    same = coarse_mesh(mesh.vertices, mesh.faces, mesh.variance, 10**6, RES)
    assert same[3] == 0.0 and len(same[1]) == len(mesh.faces)  # small enough: as it is


def test_no_voxel_above_the_level_gives_an_empty_mesh_with_a_warning(tmp_path, caplog):
    pytest.importorskip("skimage")
    grid = sphere_grid()
    for level, says in ((0.9999, "no voxel above"), (1e-6, "every voxel at or above")):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="gpom.io.mesh"):
            mesh = surface_mesh(grid, level=level)
        assert mesh.empty and mesh.vertices.shape == (0, 3) and mesh.area == 0.0
        assert says in caplog.text
    written = write_mesh_files(tmp_path, grid, level=0.9999)  # the files still come
    data, _ = _read_ply(tmp_path / "mesh.ply")
    assert len(data["vertex"]) == 0 and len(data["face"]) == 0
    assert written[0].name == "mesh.ply"


def test_a_planar_map_has_no_mesh():
    pytest.importorskip("skimage")
    g = sphere_grid()
    flat = OccupancyGrid(
        g.probability[0], g.variance[0], g.mean[0], g.classes[0], g.origin[:2], RES, g.thresholds
    )
    with pytest.raises(InputError, match="3-D"):
        surface_mesh(flat)
    with pytest.raises(InputError, match="'mesh' is not written for a 2-D map"):
        resolve_outputs(["mesh"], dim=2)


def test_a_3d_map_writes_the_mesh_by_default(tmp_path):
    pytest.importorskip("skimage")
    pytest.importorskip("matplotlib")
    assert "mesh" in available_outputs(3) and "mesh" not in available_outputs(2)
    assert "mesh" in resolve_outputs(None, dim=3)
    assert resolve_outputs(["mesh"], dim=3) == ["mesh"]
    files = write_outputs(tmp_path, sphere_grid(), ["mesh"], title="sphere")
    assert [p.name for p in files["mesh"]] == ["mesh.ply", "mesh.png"]
    assert all(p.stat().st_size > 0 for p in files["mesh"])


def test_without_scikit_image_the_mesh_is_skipped_quietly_or_refused_clearly(monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "skimage", None)  # import skimage: ImportError
    monkeypatch.setitem(sys.modules, "skimage.measure", None)
    assert "mesh" not in available_outputs(3)
    with caplog.at_level(logging.INFO, logger="gpom.io.outputs"):
        chosen = resolve_outputs(None, dim=3)
    assert "mesh" not in chosen and "npz" in chosen
    said = [r for r in caplog.records if "mesh" in r.getMessage()]
    assert len(said) == 1 and said[0].levelno == logging.INFO
    assert "pip install 'gpom[mesh]'" in said[0].getMessage()
    for dim in (3, None):
        with pytest.raises(GpomError, match=r"pip install 'gpom\[mesh\]'"):
            resolve_outputs(["npz", "mesh"], dim=dim)
    with pytest.raises(GpomError, match=r"pip install 'gpom\[mesh\]'"):
        surface_mesh(sphere_grid())


def test_the_mesh_output_is_a_setting():
    from gpom.config import OUTPUTS, MapConfig, validate

    assert "mesh" in OUTPUTS
    config = validate(MapConfig(log="x", outputs=["npz", "mesh"]))
    assert config.outputs == ["npz", "mesh"]


def test_mesh_type_is_plain_data():
    m = Mesh(np.zeros((0, 3)), np.zeros((0, 3), int), np.zeros((0, 3)), np.zeros(0), 0.5, 1.0, 0.1)
    assert m.empty and m.area == 0.0


def test_a_block_grid_meshes_as_its_dense_grid():
    """Meshed block by block (the prior between the stored blocks), the surface is the dense
    grid's: the same faces over the same vertices, welded where blocks meet."""
    pytest.importorskip("skimage")
    from gpom.core.grid import BlockGrid

    bounds = (-1.3, 2.1, 0.4, 3.9, 4.5, 2.7)  # the ball at one end, prior at the other
    pts, shape, origin = grid_points(bounds, RES)
    d = np.linalg.norm(pts - CENTRE, axis=1)
    p = np.where(d < RADIUS + 0.4, 1.0 / (1.0 + np.exp((d - RADIUS) / SOFT)), 0.2)
    var = np.where(d < RADIUS + 0.4, 0.25 + 0.1 * pts[:, 0], 0.3)
    classes = np.where(p >= 0.65, 1, np.where(p <= 0.35, 0, 2)).astype(np.uint8)
    dense = OccupancyGrid(
        probability=p.reshape(shape),
        variance=var.reshape(shape),
        mean=np.zeros(shape),
        classes=classes.reshape(shape),
        origin=origin,
        resolution=RES,
        thresholds=(0.35, 0.65),
    )
    blocks = BlockGrid.from_dense(dense, 8, (0.2, 0.3, 0.0, 0))
    assert 0 < len(blocks.blocks) < np.prod([-(-n // 8) for n in shape])  # some left out
    np.testing.assert_array_equal(blocks.to_dense().probability, dense.probability)
    for level in (0.65, 0.15):  # the ball; a surface between the ball's and the prior's
        want, got = surface_mesh(dense, level), surface_mesh(blocks, level)
        assert len(got.faces) == len(want.faces) > 100
        assert got.area == pytest.approx(want.area, rel=1e-6)  # float32 vertices
        assert got.variance_max == want.variance_max
        # each vertex is the dense mesh's (to float32's rounding), one to one, as are the faces
        from scipy.spatial import cKDTree

        dist, match = cKDTree(want.vertices).query(got.vertices)
        assert dist.max() < 1e-5 and len(np.unique(match)) == len(want.vertices)
        faces = {tuple(sorted(f)) for f in match[got.faces].tolist()}
        assert faces == {tuple(sorted(f)) for f in want.faces.tolist()}
        np.testing.assert_allclose(got.variance, want.variance[match], atol=1e-6)


def test_space_no_ray_reached_is_outside_the_surface():
    """Voxels the map calls unsure although their probability is past the occupied threshold
    (the 3-D rule for space no ray reached) are not meshed: the surface bounds what the map
    calls occupied, in a dense grid and in blocks alike."""
    pytest.importorskip("skimage")
    from gpom.core.grid import BlockGrid

    grid = sphere_grid()
    x = grid.cell_centres()[:, 0].reshape(grid.shape)
    classes = grid.classes.copy()
    classes[(x > CENTRE[0]) & (classes == 1)] = 2  # the far half of the ball: unseen
    cut = OccupancyGrid(
        probability=grid.probability,
        variance=grid.variance,
        mean=grid.mean,
        classes=classes,
        origin=grid.origin,
        resolution=RES,
        thresholds=grid.thresholds,
    )
    whole, half = surface_mesh(grid), surface_mesh(cut)
    assert np.all(half.vertices[:, 0] <= CENTRE[0] + RES)
    assert 0.4 * whole.area < half.area < 0.8 * whole.area  # a half shell and its cut face
    blocks = surface_mesh(BlockGrid.from_dense(cut, 8, (0.0, 0.0, 0.0, 0)))
    assert len(blocks.faces) == len(half.faces)
    assert blocks.area == pytest.approx(half.area, rel=1e-6)
