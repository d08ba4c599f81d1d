"""Beam mutual information against brute-force enumeration; scan gains on small rasters."""

import itertools

import numpy as np
import pytest

from gpom.baselines.log_odds import GridProbability
from gpom.core.grid import OccupancyGrid
from gpom.errors import InputError
from gpom.explore import (
    MapRaster,
    beam_information,
    information_surface,
    scan_information,
    variance_floor,
    variance_reduction,
)


def _joint(o: np.ndarray):
    """Every map of the beam's cells with its probability and the first occupied cell (n: none)."""
    n = len(o)
    for m in itertools.product((0, 1), repeat=n):
        m = np.array(m)
        pm = float(np.prod(np.where(m == 1, o, 1.0 - o)))
        hits = np.flatnonzero(m)
        yield m, pm, int(hits[0]) if hits.size else n


def _oracle_mi(o: np.ndarray) -> float:
    """I(M; Z) = H(Z) - H(Z | M) by enumerating all 2^n maps (the range names the first occupied
    cell: a noise-free step sensor)."""
    n = len(o)
    pz = np.zeros(n + 1)
    h_z_given_m = 0.0
    for _, pm, z in _joint(o):
        pz[z] += pm
        # Z is a function of M: P(z | m) is 1 for one z, and 1 * log 1 = 0
        h_z_given_m += 0.0
    h_z = -sum(p * np.log(p) for p in pz if p > 0)
    return h_z - h_z_given_m


def _oracle_mi_joint(o: np.ndarray) -> float:
    """The same MI as ``sum P(m, z) log(P(m, z) / (P(m) P(z)))``."""
    rows = list(_joint(o))
    pz = np.zeros(len(o) + 1)
    for _, pm, z in rows:
        pz[z] += pm
    return sum(pm * np.log(1.0 / pz[z]) for _, pm, z in rows if pm > 0)


def _oracle_fsmi(o: np.ndarray, d_occ: float, d_emp: float) -> float:
    """FSMI's quantity by enumeration: ``sum_z P(z) KL(q(M | z) || P(M))``, ``P(z)`` summed over
    all 2^n maps and ``q`` the cells updated by the inverse sensor model (odds x d_emp before the
    hit, x d_occ at it), its KL summed over all 2^n maps too."""
    n = len(o)
    pz = np.zeros(n + 1)
    for _, pm, z in _joint(o):
        pz[z] += pm
    odds = o / (1.0 - o)
    total = 0.0
    for z in range(n + 1):
        q_odds = odds.copy()
        q_odds[:z] *= d_emp
        if z < n:
            q_odds[z] *= d_occ
        q = q_odds / (1.0 + q_odds)
        kl = 0.0
        for m, pm, _ in _joint(o):
            qm = float(np.prod(np.where(m == 1, q, 1.0 - q)))
            kl += qm * np.log(qm / pm)
        total += pz[z] * kl
    return total


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_beam_information_is_the_exact_mutual_information(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        o = rng.uniform(0.02, 0.98, size=n)
        got = beam_information(o)
        assert got == pytest.approx(_oracle_mi(o), abs=1e-9)
        assert got == pytest.approx(_oracle_mi_joint(o), abs=1e-9)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_beam_information_finite_deltas_match_fsmi_enumerated(n):
    rng = np.random.default_rng(10 + n)
    for d_occ, d_emp in [(1.5, 0.66), (4.0, 0.25), (20.0, 0.1)]:
        o = rng.uniform(0.05, 0.95, size=n)
        assert beam_information(o, d_occ, d_emp) == pytest.approx(
            _oracle_fsmi(o, d_occ, d_emp), abs=1e-9
        )


def test_beam_information_limits_and_padding():
    o = np.array([0.3, 0.5, 0.8])
    # cells of probability 0 are padding: anywhere along the beam they change nothing
    assert beam_information(np.array([0.0, 0.3, 0.0, 0.5, 0.8, 0.0])) == pytest.approx(
        beam_information(o), abs=1e-12
    )
    # the perfect sensor is the limit of FSMI's inverse sensor model
    assert beam_information(o, 1e9, 1e-9) == pytest.approx(beam_information(o), rel=1e-6)
    # a known beam tells nothing; one unknown cell tells log 2
    assert beam_information(np.array([0.0, 0.0, 1.0, 0.5])) == pytest.approx(0.0, abs=1e-12)
    assert beam_information(np.array([0.5])) == pytest.approx(np.log(2.0))
    # batched over leading axes
    batch = np.stack([o, o[::-1]])
    assert np.allclose(beam_information(batch), [beam_information(o), beam_information(o[::-1])])
    with pytest.raises(InputError):
        beam_information(np.array([1.2]))
    with pytest.raises(InputError):
        beam_information(o, 0.5, 0.1)


def _row_world(values: np.ndarray, resolution: float = 0.5) -> MapRaster:
    """A one-row raster: the robot on cell 0, the beam's cells after it."""
    p = np.concatenate([[0.0], values])[None, :]
    return MapRaster(p, (0.0, 0.0), resolution)


def test_scan_information_samples_the_cells_along_a_beam():
    vals = np.array([0.1, 0.2, 0.5, 0.5, 0.9, 0.4])
    raster = _row_world(vals)
    pose = (0.25, 0.25, 0.0)  # centre of cell 0, looking along +x
    for m in (1, 3, 6):
        got = scan_information(raster, pose, n_beams=1, max_range=m * 0.5, outside=None)
        assert got == pytest.approx(beam_information(vals[:m]), abs=1e-12)
    # beyond the raster: unknown cells (0.5) until max range, unless the beam ends at the edge
    far = scan_information(raster, pose, n_beams=1, max_range=9 * 0.5)
    assert far == pytest.approx(beam_information(np.r_[vals, 0.5, 0.5, 0.5]), abs=1e-12)


def test_one_definition_for_every_map_type():
    rng = np.random.default_rng(3)
    p = rng.uniform(0.0, 1.0, size=(20, 30))
    origin = np.array([-1.0, 2.0])
    grid = OccupancyGrid(
        probability=p,
        variance=np.ones_like(p),
        mean=np.zeros_like(p),
        classes=np.zeros(p.shape, dtype=np.int8),
        origin=origin,
        resolution=0.2,
        thresholds=(0.3, 0.7),
    )
    baseline = GridProbability(p, (-1.0, 2.0), 0.2)
    poses = np.array([[1.0, 4.0, 0.0], [2.5, 3.1, 1.0]])
    a = scan_information(grid, poses, 24, 3.0)
    b = scan_information(baseline, poses, 24, 3.0)
    c = scan_information(MapRaster(p, origin, 0.2), poses, 24, 3.0)
    assert np.array_equal(a, b) and np.array_equal(a, c)
    assert a.shape == (2,) and np.all(a > 0)
    # one pose at a time gives the same numbers as the batch
    assert scan_information(grid, poses[1], 24, 3.0) == pytest.approx(a[1], abs=1e-12)


def _room(nx: int = 40, ny: int = 21) -> MapRaster:
    """Known free space with a wall on the left, unexplored (p = 0.5, high variance) space on the
    right; the robot in the middle of the known part."""
    p = np.full((ny, nx), 0.05)
    var = np.full((ny, nx), 0.05)
    p[:, :3] = 0.95  # wall
    p[:, 20:] = 0.5  # unexplored
    var[:, 20:] = 1.0
    return MapRaster(p, (0.0, 0.0), 0.25, variance=var)


@pytest.mark.parametrize("measure", ["variance", "entropy"])
def test_variance_reduction_prefers_unexplored_space_to_a_wall(measure):
    room = _room()
    pose_x, pose_y = 12 * 0.25 + 0.125, 10 * 0.25 + 0.125
    kw = dict(n_beams=15, max_range=4.0, fov=np.pi / 2, measure=measure)
    east = variance_reduction(room, (pose_x, pose_y, 0.0), **kw)
    west = variance_reduction(room, (pose_x, pose_y, np.pi), **kw)
    # the known cells' variance is low; their entropy (p = 0.05: 0.2 nats) less so
    assert east > (2.0 if measure == "variance" else 1.2) * west > 0.0
    # the mutual information agrees (less sharply: the known free cells' 5% of doubt counts)
    poses = [(pose_x, pose_y, 0.0), (pose_x, pose_y, np.pi)]
    mi = scan_information(room, poses, 15, 4.0, fov=np.pi / 2)
    assert mi[0] > mi[1]


def test_variance_reduction_on_one_beam_by_hand():
    vals = np.array([0.1, 0.5, 0.5, 0.9])
    var = np.array([0.0, 0.2, 1.0, 1.0, 0.5])[None, :]
    raster = MapRaster(np.concatenate([[0.0], vals])[None, :], (0.0, 0.0), 0.5, variance=var)
    reach = np.concatenate([[1.0], np.cumprod(1.0 - vals)[:-1]])
    want = np.sum(reach * var[0, 1:])
    got = variance_reduction(raster, (0.25, 0.25, 0.0), n_beams=1, max_range=2.0, outside=None)
    assert got == pytest.approx(want, abs=1e-12)
    # a noisy observation removes less: s^4 / (s^2 + noise)
    s2 = var[0, 1:]
    noisy = variance_reduction(
        raster, (0.25, 0.25, 0.0), n_beams=1, max_range=2.0, outside=None, noise_variance=0.5
    )
    assert noisy == pytest.approx(np.sum(reach * s2 * s2 / (s2 + 0.5)), abs=1e-12)
    # two beams through the same cells count them once (the larger visibility)
    twice = variance_reduction(
        raster, (0.25, 0.25, 0.0), n_beams=2, max_range=2.0, fov=1e-6, outside=None
    )
    assert twice == pytest.approx(want, abs=1e-9)


def test_variance_floor_removes_only_the_variance_above_it():
    vals = np.array([0.1, 0.2, 0.5, 0.9])
    var = np.array([0.0, 0.3, 0.1, 2.0, 1.5])[None, :]
    raster = MapRaster(np.concatenate([[0.0], vals])[None, :], (0.0, 0.0), 0.5, variance=var)
    reach = np.concatenate([[1.0], np.cumprod(1.0 - vals)[:-1]])
    kw = dict(n_beams=1, max_range=2.0, outside=None)
    for floor, noise in [(0.2, 0.0), (0.2, 0.5), (0.0, 0.5), (5.0, 0.0)]:
        u = np.maximum(var[0, 1:] - floor, 0.0)
        want = np.sum(reach * u * u / np.maximum(u + noise, 1e-300))
        got = variance_reduction(raster, (0.25, 0.25, 0.0), noise_variance=noise, floor=floor, **kw)
        assert got == pytest.approx(want, abs=1e-12)
    # "free": the median variance of the cells classified free (p <= 0.3: the first two)
    assert variance_floor(raster) == pytest.approx(np.median([0.0, 0.3, 0.1]))
    free = variance_reduction(raster, (0.25, 0.25, 0.0), floor="free", **kw)
    fixed = variance_reduction(raster, (0.25, 0.25, 0.0), floor=0.1, **kw)
    assert free == pytest.approx(fixed, abs=1e-12)
    with pytest.raises(InputError, match="floor"):
        variance_reduction(raster, (0.25, 0.25, 0.0), floor="median", **kw)
    with pytest.raises(InputError, match="floor"):
        variance_reduction(raster, (0.25, 0.25, 0.0), floor=-1.0, **kw)


def test_variance_floor_prefers_a_far_unexplored_room_to_the_seen_one():
    """Seen free space (variance 0.15 everywhere), an unexplored room (variance 2) in reach of
    one pose only: with the floor, a scan where everything was seen gains nothing, and one that
    reaches the unexplored room keeps most of its gain."""
    ny, nx = 21, 60
    p = np.full((ny, nx), 0.05)
    var = np.full((ny, nx), 0.15)
    p[:, 45:] = 0.5
    var[:, 45:] = 2.0
    room = MapRaster(p, (0.0, 0.0), 0.25, variance=var)
    poses = np.array([[5.125, 2.625, 0.0], [9.125, 2.625, 0.0]])  # in the seen part; nearer
    kw = dict(n_beams=36, max_range=3.0, noise_variance=1.0)
    plain = variance_reduction(room, poses, **kw)
    floored = variance_reduction(room, poses, floor="free", **kw)
    assert variance_floor(room) == pytest.approx(0.15)
    assert floored[0] == 0.0  # nothing left to remove where everything in reach was seen
    assert plain[0] > 0.0  # without the floor the seen room still looks worth something
    assert floored[1] > 0.5 * plain[1]


def test_variance_floor_needs_a_variance():
    with pytest.raises(InputError, match="variance"):
        variance_floor(MapRaster(np.full((3, 3), 0.5)))
    # no free cell: nothing is known to be at the floor
    assert variance_floor(MapRaster(np.full((3, 3), 0.5), variance=np.ones((3, 3)))) == 0.0


def test_variance_reduction_needs_a_variance():
    raster = MapRaster(np.full((5, 5), 0.5))
    with pytest.raises(InputError, match="entropy"):
        variance_reduction(raster, (2.5, 2.5))
    assert variance_reduction(raster, (2.5, 2.5), measure="entropy", max_range=2.0) > 0


def test_clear_free_lets_beams_through_free_cells():
    vals = np.r_[np.full(10, 0.2), 0.5]
    raster = _row_world(vals)
    kw = dict(n_beams=1, max_range=11 * 0.5, outside=None)
    plain = scan_information(raster, (0.25, 0.25, 0.0), **kw)
    clear = scan_information(raster, (0.25, 0.25, 0.0), clear_free=True, **kw)
    assert clear == pytest.approx(np.log(2.0))
    assert plain > 0 and plain != pytest.approx(clear)


def test_information_surface_matches_scan_information():
    room = _room(24, 12)
    surf = information_surface(room, n_beams=12, max_range=2.0, stride=3)
    assert surf.values.shape == room.shape
    free = room.free
    assert np.all(np.isnan(surf.values[~free]))
    assert np.all(surf.rows % 3 == 0) and np.all(surf.cols % 3 == 0)
    assert np.all(free[surf.rows, surf.cols])
    k = len(surf.gains) // 2
    pose = room.centre(surf.rows[k], surf.cols[k])
    assert surf.gains[k] == pytest.approx(scan_information(room, pose, 12, 2.0), abs=1e-12)
    # nearer the unexplored part, more to learn
    row = surf.values[surf.rows[0]]
    known = row[np.isfinite(row)]
    assert known[-1] > known[0]
    var = information_surface(room, n_beams=12, max_range=2.0, stride=3, gain="variance")
    assert np.array_equal(np.isnan(var.values), np.isnan(surf.values))
