import numpy as np
import pytest

from gpom.core.geometry import beam_points
from gpom.core.uncertainty import UnscentedTransform, beam_jacobians, psd_sqrt
from reference import monte_carlo_beam_point

CASES = [
    # pose, pose_cov diag, r, phi, range std, bearing std, mount, fraction
    ((1.0, -2.0, 0.3), (0.04, 0.02, 0.003), 10.0, 0.4, 0.05, 0.01, (0.2, 0.0, 0.0), 1.0),
    ((0.0, 0.0, -1.2), (0.01, 0.01, 0.0004), 25.0, -1.0, 0.1, 0.005, (0.0, 0.1, 0.1), 1.0),
    ((5.0, 5.0, 2.0), (0.09, 0.01, 0.01), 8.0, 1.2, 0.5, 0.0, (0.0, 0.0, 0.0), 0.5),
]


@pytest.mark.parametrize("case", CASES)
def test_unscented_transform_matches_monte_carlo(case):
    pose, cov_diag, r, phi, sr, sphi, mount, frac = case
    pose_cov = np.diag(cov_diag)
    pose_cov[0, 1] = pose_cov[1, 0] = 0.3 * np.sqrt(cov_diag[0] * cov_diag[1])
    n = 100_000
    mc_mean, mc_cov = monte_carlo_beam_point(
        np.array(pose), pose_cov, r, phi, sr, sphi, np.array(mount), frac, n
    )
    mu, S = UnscentedTransform().transform_beam_points(
        np.array([pose]),
        pose_cov[None],
        np.array([r]),
        np.array([phi]),
        np.array([sr]),
        np.array([sphi]),
        np.array([frac]),
        np.array([mount]),
    )
    # mean: within 5 Monte Carlo standard errors (plus a small absolute slack for UT bias)
    se = np.sqrt(np.diag(mc_cov) / n)
    np.testing.assert_array_less(np.abs(mu[0] - mc_mean), 5 * se + 1e-3)
    # covariance: within 3% of its scale (MC relative error ~ sqrt(2/n) = 0.45%)
    scale = np.sqrt(np.outer(np.diag(mc_cov), np.diag(mc_cov)))
    np.testing.assert_array_less(np.abs(S[0] - mc_cov) / scale, 0.03)


def test_zero_covariance_gives_the_exact_point():
    mu, S = UnscentedTransform().transform_beam_points(
        np.array([[1.0, 2.0, 0.5]]),
        np.zeros((1, 3, 3)),
        np.array([3.0]),
        np.array([0.1]),
        np.zeros(1),
        np.zeros(1),
        np.array([0.5]),
        np.zeros((1, 3)),
    )
    expected = np.array([1 + 1.5 * np.cos(0.6), 2 + 1.5 * np.sin(0.6)])
    np.testing.assert_allclose(mu[0], expected, atol=1e-12)
    np.testing.assert_allclose(S[0], 0.0, atol=1e-15)


def test_psd_sqrt_handles_singular_matrices():
    A = np.array([[[4.0, 2.0], [2.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]]])
    R = psd_sqrt(A)
    np.testing.assert_allclose(R @ R.swapaxes(-1, -2), A, atol=1e-12)


def _heading_only(std: float, r: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Unscented and true covariance of a hit at ``r`` straight ahead of a pose whose heading
    alone is uncertain: ``r (cos t, sin t)``, ``t ~ N(0, std^2)``, in closed form."""
    from gpom.core.uncertainty import UnscentedTransform

    one = np.ones(1)
    _, cov = UnscentedTransform().transform_beam_points(
        np.zeros((1, 3)), np.diag([0.0, 0.0, std**2])[None], r * one, 0 * one, 0 * one,
        0 * one, one, np.zeros((1, 3)),
    )  # fmt: skip
    v = std**2
    true = r**2 * np.diag([(1 + np.exp(-2 * v)) / 2 - np.exp(-v), (1 - np.exp(-2 * v)) / 2])
    return cov[0], true


def test_unscented_transform_is_within_five_percent_up_to_its_heading_limit():
    from gpom.core.uncertainty import HEADING_STD_LIMIT

    def error(std):
        ut, true = _heading_only(std)
        return np.linalg.norm(ut - true) / np.linalg.norm(true)

    assert error(0.1) < 0.015
    assert error(HEADING_STD_LIMIT) < 0.05
    assert error(0.3) > 0.10 and error(0.5) > 0.30  # beyond it, as documented
    ut, true = _heading_only(0.5)
    assert ut[0, 0] / true[0, 0] > 2.5  # along the beam overstated


def test_training_points_warn_beyond_the_heading_limit(caplog):
    import logging

    from gpom import Scan
    from gpom.core.training import training_points

    def scan(std):
        return Scan([0, 0, 0], [3.0, 3.0], [0.0, 0.1], pose_cov=np.diag([0.01, 0.01, std**2]))

    with caplog.at_level(logging.WARNING, logger="gpom.core.training"):
        training_points([scan(0.1), scan(0.15)])
    assert not caplog.records
    with caplog.at_level(logging.WARNING, logger="gpom.core.training"):
        training_points([scan(0.1), scan(0.35), scan(0.3)])
    (record,) = caplog.records
    assert "2 of 3 scans" in record.getMessage() and "0.35 rad, scans[1]" in record.getMessage()


CASES_3D = [
    # pose, pose_cov diag, r, (azimuth, elevation), range std, angle std, mount, fraction
    (
        (1.0, -2.0, 0.5, 0.05, -0.1, 0.3),
        (0.04, 0.02, 0.01, 0.002, 0.003, 0.004),
        6.0,
        (0.4, 0.2),
        0.05,
        0.01,
        (0.2, 0.0, 0.3, 0.0, 0.1, 0.0),
        1.0,
    ),
    (
        (0.0, 0.0, 1.0, 0.0, 0.0, -1.2),
        (0.01, 0.01, 0.0, 0.0, 0.0, 0.0004),
        12.0,
        (-1.0, -0.4),
        0.1,
        0.005,
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        0.5,
    ),
]


@pytest.mark.parametrize("case", CASES_3D)
def test_unscented_transform_3d_matches_monte_carlo(case):
    from reference import monte_carlo_beam_point_3d

    pose, cov_diag, r, angles, sr, sa, mount, frac = case
    pose = np.array(pose)
    pose_cov = np.diag(cov_diag)
    pose_cov[0, 5] = pose_cov[5, 0] = 0.5 * np.sqrt(cov_diag[0] * cov_diag[5])
    n = 200_000
    mc_mean, mc_cov = monte_carlo_beam_point_3d(
        pose, pose_cov, r, np.array(angles), sr, sa, np.array(mount), frac, n
    )
    mu, S = UnscentedTransform().transform_beam_points(
        pose[None],
        pose_cov[None],
        np.array([r]),
        np.array([angles]),
        np.array([sr]),
        np.array([sa]),
        np.array([frac]),
        np.array([mount]),
    )
    assert mu.shape == (1, 3) and S.shape == (1, 3, 3)
    np.testing.assert_array_equal(S[0], S[0].T)
    se = np.sqrt(np.diag(mc_cov) / n)
    np.testing.assert_array_less(np.abs(mu[0] - mc_mean), 5 * se + 1e-3)
    scale = np.sqrt(np.outer(np.diag(mc_cov), np.diag(mc_cov)))
    np.testing.assert_array_less(np.abs(S[0] - mc_cov) / scale, 0.03)


@pytest.mark.parametrize("exact", [(), (1,), (0, 1, 2)])
def test_3d_sigma_points_rotate_each_scans_poses_once_and_match_the_general_transform(exact):
    # the structured 3-D path against the general one: every sigma point of the 9-vector
    # input put through beam_points, for points of several scans with full pose covariances
    # (and scans told their poses exactly: their 12 pose sigma points folded onto the mean's)
    from gpom.core.geometry import beam_points

    rng = np.random.default_rng(4)
    n_scans, n = 3, 200
    pose = np.column_stack([rng.normal(0, 5, (n_scans, 3)), rng.uniform(-0.5, 0.5, (n_scans, 3))])
    a = rng.normal(0, 0.05, (n_scans, 6, 6))
    pose_cov = a @ a.swapaxes(1, 2)
    pose_cov[list(exact)] = 0.0
    mount = np.column_stack([rng.normal(0, 0.3, (n_scans, 3)), rng.normal(0, 0.2, (n_scans, 3))])
    scan = rng.integers(0, n_scans, n)
    ranges, fraction = rng.uniform(0.5, 20, n), rng.uniform(0.1, 1.0, n)
    angles = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.4, 0.4, n)])
    range_std, bearing_std = rng.uniform(0.01, 0.1, n), rng.uniform(0.001, 0.01, n)
    ut = UnscentedTransform()
    mean, cov = ut.transform_beam_points(
        pose, pose_cov, ranges, angles, range_std, bearing_std, fraction, mount, scan
    )
    root = np.zeros((n, 9, 9))
    root[:, :6, :6] = psd_sqrt(pose_cov)[scan]
    root[:, 6, 6], root[:, 7, 7], root[:, 8, 8] = range_std, bearing_std, bearing_std
    sig = ut.sigma_points(np.column_stack([pose[scan], ranges, angles]), root)
    at = fraction[:, None] * sig[..., 6]
    pts = beam_points(sig[..., :6], mount[scan][:, None], at, sig[..., 7:])
    wm, wc, _ = ut.weights(9)
    want = np.einsum("k,nkd->nd", wm, pts)
    dev = pts - want[:, None]
    np.testing.assert_allclose(mean, want, rtol=0, atol=1e-11)
    np.testing.assert_allclose(cov, np.einsum("k,nki,nkj->nij", wc, dev, dev), rtol=0, atol=1e-11)


@pytest.mark.parametrize("exact", [(), (1,)])
def test_2d_sigma_points_share_each_scans_poses_and_match_the_general_transform(exact):
    # the planar path (each scan's 7 sigma poses' sensor positions once, no sigma points of a
    # point's own) against every sigma point of the 5-vector input put through beam_points,
    # for points of several scans with full pose covariances, mounts, fractions along the beam
    # and beams without range noise (no return): the same bits
    from gpom.core.geometry import beam_points

    rng = np.random.default_rng(5)
    n_scans, n = 4, 300
    pose = np.column_stack([rng.normal(0, 50, (n_scans, 2)), rng.uniform(-np.pi, np.pi, n_scans)])
    a = rng.normal(0, 0.2, (n_scans, 3, 3))
    pose_cov = a @ a.swapaxes(1, 2)
    pose_cov[list(exact)] = 0.0
    mount = np.column_stack([rng.normal(0, 0.3, (n_scans, 2)), rng.normal(0, 0.2, n_scans)])
    scan = rng.integers(0, n_scans, n)
    ranges, fraction = rng.uniform(0.5, 40, n), rng.uniform(0.05, 1.0, n)
    bearings = rng.uniform(-np.pi, np.pi, n)
    range_std = np.where(rng.random(n) < 0.2, 0.0, rng.uniform(0.01, 0.1, n))
    bearing_std = rng.uniform(0.001, 0.01, n)
    ut = UnscentedTransform()
    mean, cov = ut.transform_beam_points(
        pose, pose_cov, ranges, bearings, range_std, bearing_std, fraction, mount, scan
    )
    root = np.zeros((n, 5, 5))
    root[:, :3, :3] = psd_sqrt(pose_cov)[scan]
    root[:, 3, 3], root[:, 4, 4] = range_std, bearing_std
    sig = ut.sigma_points(np.column_stack([pose[scan], ranges, bearings]), root)
    at = fraction[:, None] * sig[..., 3]
    pts = beam_points(sig[..., :3], mount[scan][:, None], at, sig[..., 4])
    wm, wc, _ = ut.weights(5)
    want = np.einsum("k,nkd->nd", wm, pts)
    dev = pts - want[:, None]
    np.testing.assert_array_equal(mean, want)
    w = dev * wc[None, :, None]  # the transform's own sums (three entries of each 2 x 2)
    np.testing.assert_array_equal(cov[:, 0, 0], np.einsum("nk,nk->n", w[..., 0], dev[..., 0]))
    np.testing.assert_array_equal(cov[:, 0, 1], np.einsum("nk,nk->n", w[..., 0], dev[..., 1]))
    np.testing.assert_array_equal(cov[:, 1, 1], np.einsum("nk,nk->n", w[..., 1], dev[..., 1]))


def test_beam_jacobians_rotate_about_the_sensor():
    pose = np.array([[1.0, 2.0, 0.3]])
    cov = np.diag([0.01, 0.02, 1e-6])[None]
    r, phi = np.array([1.0, 3.0]), np.array([0.2, -1.0])
    J = beam_jacobians(pose, cov, np.zeros((1, 3)), r, phi, np.zeros(2, dtype=int))
    d = beam_points(pose[[0, 0]], np.zeros(3), r, phi) - pose[0, :2]
    expected = np.zeros((2, 2, 3))
    expected[:, 0, 0] = expected[:, 1, 1] = 1.0
    expected[:, 0, 2], expected[:, 1, 2] = -d[:, 1], d[:, 0]
    np.testing.assert_allclose(J, expected, atol=1e-5)
