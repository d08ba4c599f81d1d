"""GPOccupancyMap end to end on tiny analytic scenes."""

import numpy as np
import pytest

from gpom import Scan, SensorModel
from gpom.core.classifier import Occupancy
from gpom.core.gp import LocalGP, optimize_hyperparameters
from gpom.core.mapper import GPOccupancyMap
from gpom.errors import InputError, NotFittedError
from gpom.kernels import NeuralNetworkKernel, SquaredExponentialKernel
from scenes import room_scans

FAST = dict(quadrature_points=2, max_points=150, n_restarts=0, free_spacing=0.6)


@pytest.fixture(scope="module")
def room():
    return room_scans(pose_std=(0.05, 0.05, 0.01), range_std=0.02)


@pytest.fixture(scope="module")
def fitted(room):
    return GPOccupancyMap(**FAST).fit(room)


def test_map_of_a_room(fitted):
    # the room's inside free, its walls (at |x|, |y| = 3) and what lies behind them occupied
    assert fitted.predict_proba(np.array([[0.0, 0.0], [2.0, 1.0], [-1.0, -2.2]])).max() < 0.2
    assert fitted.predict_proba(np.array([[3.3, 0.5], [-0.5, -3.3]])).min() > 0.8
    g = fitted.grid((-4, -4, 4, 4), 0.5)
    assert g.shape == (16, 16)
    np.testing.assert_allclose(g.origin, [-4, -4])
    assert g.classes[8, 8] == Occupancy.FREE
    assert np.all(np.isfinite(g.probability)) and np.all(g.variance >= 0)
    # the same point gets the same answer whatever it is queried with (multi-resolution)
    fine = fitted.grid((-1, -1, 1, 1), 0.25)
    np.testing.assert_allclose(
        fine.probability.ravel(), fitted.predict_proba(fine.cell_centres()), atol=1e-12
    )


def test_hyperparameters_and_plsc_are_optima_of_their_objectives(room, monkeypatch):
    # capture what the fit optimises, then check its answer against independent evaluations
    import gpom.core.mapper
    from gpom.core.classifier import PLSC
    from reference import log_marginal_likelihood_dense, plsc_objective_naive

    seen = {}

    def spy_optimize(kernel, noise, noise_bounds, datasets, **kw):
        seen["datasets"], seen["quadrature"] = datasets, kw["quadrature"]
        return optimize_hyperparameters(kernel, noise, noise_bounds, datasets, **kw)

    class SpyPLSC(PLSC):
        def fit(self, mean, var, y):
            seen["plsc"] = (mean, var, y)
            return super().fit(mean, var, y)

    monkeypatch.setattr(gpom.core.mapper, "optimize_hyperparameters", spy_optimize)
    monkeypatch.setattr(gpom.core.calibration, "PLSC", SpyPLSC)
    m = GPOccupancyMap(**FAST).fit(room)
    quad = seen["quadrature"]

    def lml(theta):
        k = m.kernel_.with_theta(theta[:-1])
        return sum(
            log_marginal_likelihood_dense(k.expected(mu, S, quadrature=quad), y, np.exp(theta[-1]))
            for mu, S, y in seen["datasets"]
        )

    best = np.append(m.kernel_.theta, np.log(m.noise_))
    assert m.log_marginal_likelihood_ == pytest.approx(lml(best), rel=1e-8)
    bounds = np.vstack([m.kernel_.bounds, np.log(m.noise_bounds)])
    for i in range(len(best)):  # no step along any axis, inside the bounds, does better
        for step in (-0.05, 0.05):
            t = best.copy()
            t[i] = np.clip(t[i] + step, *bounds[i])
            assert lml(t) <= m.log_marginal_likelihood_ + 1e-4 * abs(m.log_marginal_likelihood_)
    # the PLSC: no neighbouring offset or scale gives its predictions a higher likelihood
    c, s = m.classifier_.offset_, m.classifier_.scale_
    top = plsc_objective_naive(c, s, *seen["plsc"])
    for dc, ds in [(-0.02, 0), (0.02, 0), (0, -0.02), (0, 0.02)]:
        if s + ds >= 0:  # scale >= 0 is the domain
            assert plsc_objective_naive(c + dc, s + ds, *seen["plsc"]) <= top + 1e-6


def test_a_long_thin_fit_region_uses_only_the_points_inside_it(room, monkeypatch):
    import gpom.core.calibration

    region = (-3.0, -0.5, 3.0, 0.5)
    centre = np.array([0.0, 0.0])
    fitted_inputs = []

    class Spy(LocalGP):
        def fit(self, mu, S, y, extra_noise=None):
            fitted_inputs.append(mu + centre)  # the region's points, in its local frame
            return super().fit(mu, S, y, extra_noise)

    monkeypatch.setattr(gpom.core.calibration, "LocalGP", Spy)
    kw = dict(FAST, max_points=100_000, optimize=False, fit_region=region)
    m = GPOccupancyMap(**kw).fit(room)
    t = m.training_.mean
    inside = (np.abs(t[:, 0]) <= 3.0) & (np.abs(t[:, 1]) <= 0.5)
    assert len(fitted_inputs) == 1  # the PLSC's leave-one-out fit on the one region
    used = fitted_inputs[0]
    assert np.all((np.abs(used[:, 0]) <= 3.0 + 1e-9) & (np.abs(used[:, 1]) <= 0.5 + 1e-9))
    assert len(used) == inside.sum() < 0.5 * len(t)  # every point inside, and only those
    np.testing.assert_allclose(np.sort(used[:, 0]), np.sort(t[inside, 0]), atol=1e-12)


def test_jitter_is_logged_once_per_fit_and_per_prediction_not_per_tile(caplog):
    import logging

    # exact inputs, no noise, a smooth kernel: every region's and tile's Gram needs jitter
    exact = room_scans()
    kw = dict(FAST, kernel=SquaredExponentialKernel(1.0, 20.0), noise=0.0, noise_bounds="fixed")
    caplog.set_level(logging.INFO, logger="gpom")
    m = GPOccupancyMap(optimize=False, **kw).fit(exact)
    g = m.grid((-4, -4, 4, 4), 0.5)
    assert g.info["tiles"] > 4
    jitter = [r.getMessage() for r in caplog.records if "jitter" in r.getMessage()]
    assert len(jitter) == 2, jitter
    assert jitter[0].startswith("GPOccupancyMap.fit: ")
    # one line for every GP of every tile (split tiles have several)
    head = jitter[1].split(" covariance matrices")[0]
    assert head.startswith("GPOccupancyMap.predict: ")
    assert int(head.split(": ")[1]) >= g.info["tiles"]


def test_tiled_prediction_equals_one_global_gp(room):
    kernel = SquaredExponentialKernel(1.0, 0.7)
    m = GPOccupancyMap(
        kernel,
        noise=0.3,
        optimize=False,
        margin=50.0,
        max_points=100_000,
        free_spacing=0.8,
        tile_size=1.5,
    ).fit(room)
    X = np.random.default_rng(0).uniform(-3.5, 3.5, size=(200, 2))
    mean, var = m.predict(X)
    t = m.training_
    gp = LocalGP(kernel, 0.3).fit(t.mean, t.cov, t.y)
    ref_mean, ref_var = gp.predict(X)
    np.testing.assert_allclose(mean, ref_mean, atol=1e-9)
    np.testing.assert_allclose(var, ref_var, atol=1e-9)


def test_shifting_the_scene_leaves_probabilities_unchanged(room):
    far = room_scans(pose_std=(0.05, 0.05, 0.01), range_std=0.02, shift=(1000.0, -500.0))
    X = np.random.default_rng(1).uniform(-3.5, 3.5, size=(100, 2))
    p0 = GPOccupancyMap(**FAST).fit(room).predict_proba(X)
    p1 = GPOccupancyMap(**FAST).fit(far).predict_proba(X + [1000.0, -500.0])
    np.testing.assert_allclose(p1, p0, atol=1e-6)
    assert np.ptp(p0) > 0.5  # the test means something: the map is not flat


def test_inflated_input_noise_gives_larger_variance_near_the_noisy_points():
    kw = dict(optimize=False, kernel=NeuralNetworkKernel(1.0, 1.0, 0.5), noise=0.3, **FAST)
    quiet = GPOccupancyMap(**kw).fit(room_scans(pose_std=(0.01, 0.01, 0.001)))
    noisy = GPOccupancyMap(**kw).fit(room_scans(pose_std=(0.3, 0.3, 0.05)))
    wall = np.column_stack([np.full(20, 3.0), np.linspace(-2, 2, 20)])
    _, v_quiet = quiet.predict(wall)
    _, v_noisy = noisy.predict(wall)
    assert np.median(v_noisy / v_quiet) > 1.5


def test_grid_over_unscanned_space_uses_the_prior_and_counts_it(fitted):
    g = fitted.grid((20, 20, 24, 24), 0.5)
    assert g.info["empty_tiles"] == g.info["tiles"] > 0
    assert np.all(np.isfinite(g.probability)) and np.all(g.mean == 0)
    # the prior variance k(x, x) in each tile's local frame (R&W eq. 4.29 written out in
    # tests/reference.py), blended across tile borders like any prediction: precisions add
    # with the blend weights
    from reference import nn_kernel_naive

    k = fitted.kernel_
    centres = g.cell_centres()
    precision = np.zeros(len(centres))
    for tile, rows in fitted.tiles(centres):
        local = centres[rows] - fitted.tiling_.centre(tile)
        prior = [nn_kernel_naive(x, x, k.variance, k.bias, k.lengthscale) for x in local]
        precision[rows] += fitted.tiling_.blend_weights(centres[rows], tile) / np.array(prior)
    np.testing.assert_allclose(g.variance.ravel(), 1.0 / precision, rtol=1e-10)
    # far from the origin: in global coordinates the prior would be another
    far = nn_kernel_naive(centres[0], centres[0], k.variance, k.bias, k.lengthscale)
    assert abs(far - g.variance.ravel()[0]) > 1e-3 * k.variance


def test_bad_input_gives_clear_errors(room):
    with pytest.raises(NotFittedError):
        GPOccupancyMap().predict(np.zeros((1, 2)))
    with pytest.raises(InputError, match="no scans"):
        GPOccupancyMap().fit([])
    empty = Scan(np.zeros(3), np.zeros(0), np.zeros(0))
    with pytest.raises(InputError, match="no usable beams"):
        GPOccupancyMap().fit([empty])
    only_max_range = Scan(np.zeros(3), np.full(5, np.inf), np.linspace(-1, 1, 5))
    with pytest.raises(InputError, match="one class"):
        GPOccupancyMap().fit([only_max_range])
    with pytest.raises(InputError, match="points"):
        GPOccupancyMap(**FAST).fit(room).predict(np.array([[np.nan, 0.0]]))
    with pytest.raises(InputError, match="thresholds"):
        GPOccupancyMap(free_threshold=0.8, occupied_threshold=0.2).fit(room)
    with pytest.raises(InputError, match="tile_size"):
        GPOccupancyMap(tile_size=0).fit(room)


def test_nan_inf_and_negative_ranges_are_dropped_or_free_and_counted(room):
    s = room[0]
    r = s.ranges.copy()
    r[:3] = np.nan
    r[3:5] = -1.0
    r[5:7] = np.inf
    bad = Scan(s.pose, r, s.bearings, s.pose_cov, s.sensor)
    m = GPOccupancyMap(**FAST).fit([bad, *room[1:]])
    assert m.training_.counts["invalid_beams"] == 5
    assert m.training_.counts["max_range_beams"] == 2
    g = m.grid((-4, -4, 4, 4), 0.5)
    assert np.all(np.isfinite(g.probability))


def test_several_platforms_in_one_fit(room):
    noisy = SensorModel(range_std=0.3, bearing_std=0.01, name="noisy")
    other = [Scan(s.pose, s.ranges, s.bearings, s.pose_cov, noisy) for s in room]
    m = GPOccupancyMap(**FAST).fit([*room, *other])
    t = m.training_
    hits = t.y > 0
    first = hits & (t.scan < len(room))
    second = hits & (t.scan >= len(room))
    # the noisy platform's hits carry more input variance than the accurate one's
    tr = np.trace(t.cov, axis1=1, axis2=2)
    assert np.median(tr[second]) > 10 * np.median(tr[first])


def test_tiles_are_independent_units_of_work(fitted):
    X = np.random.default_rng(5).uniform(-3.5, 3.5, size=(300, 2))
    mean, var = fitted.predict(X)
    tiles = fitted.tiles(X)
    counts = np.bincount(np.concatenate([rows for _, rows in tiles]), minlength=len(X))
    assert counts.min() >= 1 and counts.max() <= 4  # each point blends at most four tiles
    results = [None] * len(tiles)
    for k in reversed(range(len(tiles))):  # any order gives the same numbers
        tile, rows = tiles[k]
        results[k] = fitted.predict_tile(tile, X[rows])
    m, v = fitted.combine(X, tiles, results)
    np.testing.assert_array_equal(m, mean)
    np.testing.assert_array_equal(v, var)
    np.testing.assert_array_equal(fitted.proba_from_latent(mean, var), fitted.predict_proba(X))


def test_blend_weights_are_a_partition_of_unity(fitted):
    X = np.random.default_rng(6).uniform(-10, 10, size=(500, 2))
    total = np.zeros(len(X))
    for tile, rows in fitted.tiles(X):
        w = fitted.tiling_.blend_weights(X[rows], tile)
        assert np.all((w > 0) & (w <= 1))
        total[rows] += w
    np.testing.assert_allclose(total, 1.0, atol=1e-12)


def test_no_seams_at_tile_borders(fitted):
    # the map is continuous across a tile border: predictions just either side agree
    origin, size = fitted.tiling_.origin, fitted.tiling_.size
    border_x = origin[0] + 2 * size
    ys = np.linspace(-2.5, 2.5, 40)
    eps = 1e-6
    left = fitted.predict_proba(np.column_stack([np.full(40, border_x - eps), ys]))
    right = fitted.predict_proba(np.column_stack([np.full(40, border_x + eps), ys]))
    np.testing.assert_allclose(left, right, atol=1e-4)


def test_a_raster_answers_for_the_cell_each_point_falls_in(fitted):
    grid = fitted.grid((-2.0, -1.0, 2.0, 3.0), 0.5)
    centres = grid.cell_centres()
    np.testing.assert_array_equal(grid.probability_at(centres), grid.probability.ravel())
    # anywhere in a cell: that cell's value; outside the raster: unknown
    jitter = centres + np.random.default_rng(0).uniform(-0.249, 0.249, centres.shape)
    np.testing.assert_array_equal(grid.probability_at(jitter), grid.probability.ravel())
    outside = np.array([[-2.01, 0.0], [2.0, 0.0], [0.0, 3.0], [np.nan, 0.0]])
    np.testing.assert_array_equal(grid.probability_at(outside), 0.5)


def test_default_hyperparameters_end_inside_their_bounds():
    # the first 40 scans of the simulated street, sparse regime: the default kernel (bias
    # fixed, the direction along which bias and length scale trade) learns an interior optimum
    from gpom.core.mapper import default_kernel
    from gpom.sim import laser, streets

    scans = laser.REGIMES["sparse"].simulate(streets.street(0), "vehicle", rng=0)[:40]
    m = GPOccupancyMap().fit(scans)
    bounds = np.vstack([m.kernel_.bounds, np.log(m.noise_bounds)])
    theta = np.append(m.kernel_.theta, np.log(m.noise_))
    assert len(theta) == 3 and [h.name for h in m.kernel_.hyperparameters if not h.fixed] == [
        "variance",
        "lengthscale",
    ]
    assert np.all(theta > bounds[:, 0] + 0.05) and np.all(theta < bounds[:, 1] - 0.05)
    assert m.kernel_.bias == default_kernel().bias == 10.0


@pytest.fixture(scope="module")
def thin_wall():
    from scenes import thin_wall_scans

    return GPOccupancyMap().fit(thin_wall_scans())


def test_a_densely_scanned_wall_is_as_thin_as_the_sensor_noise(thin_wall):
    # the wall is 0.1 m thick and each face is seen with 0.02 m range noise: occupied across
    # it for no more than the wall and two standard deviations a side (0.3 m); one GP per
    # tile, its draw spread over the whole window, drew it 0.4-0.6 m thick
    g = thin_wall.grid((3, 3, 9, 5), 0.05)
    thickness = (g.classes == Occupancy.OCCUPIED).sum(axis=0) * 0.05
    assert np.median(thickness) <= 0.25 + 1e-9
    assert thickness.max() <= 0.3 + 1e-9
    assert thickness.min() >= 0.1 - 1e-9  # and the wall is there along its whole length
    # split tiles did the work: the wall's tiles are served by many small GPs
    tree, _ = thin_wall._tile_gp(thin_wall.tiling_.index_of(np.array([[6.0, 4.0]]))[0])
    assert tree.n_leaves >= 4


def test_a_point_query_fits_only_the_parts_of_split_tiles_it_needs(thin_wall, monkeypatch):
    fits = []
    fit_gp = GPOccupancyMap._fit_gp
    monkeypatch.setattr(
        GPOccupancyMap, "_fit_gp", lambda self, *a: fits.append(1) or fit_gp(self, *a)
    )
    bounds, r = (5.0, 3.0, 7.0, 5.0), 0.05  # the wall's split tiles
    thin_wall.state_.forget()
    centres = thin_wall.grid(bounds, r).cell_centres()
    whole = len(fits)
    X = centres[np.random.default_rng(0).choice(len(centres), 5, replace=False)]
    full = thin_wall.predict(X)  # by the whole trees the raster left in the cache
    thin_wall.state_.forget()
    fits.clear()
    part = thin_wall.predict(X)
    assert 0 < len(fits) < whole / 2  # a few points: a few of the leaves
    part_fits = list(fits)
    for got, want in zip(part, full, strict=True):
        np.testing.assert_array_equal(got, want)  # the same GPs, bit for bit
    fits.clear()
    again = thin_wall.predict(X)  # the partial trees were kept, and serve these points
    assert not fits
    np.testing.assert_array_equal(again[0], full[0])
    thin_wall.grid(bounds, r)  # a query beyond their parts fits the parts it needs
    assert len(fits) == whole - len(part_fits)


def test_variance_is_low_where_seen_and_rises_smoothly_to_the_prior(thin_wall):
    """The paper's Fig. 3(c): no tile outline nor stripe where tiles disagree far from data."""
    g = thin_wall.grid((-3, -3, 15, 11), 0.05)
    var = g.variance
    # a tile's variance is at most its prior, which for the NN kernel grows from the tile's
    # centre; the blend (a product of experts) never exceeds the GPs it blends
    reach = 0.5 + 0.2  # a tile's GP serves points up to (0.5 + BLEND) tile widths off centre
    prior_max = thin_wall.kernel_.diag(np.full((1, 2), reach * thin_wall.tile_size))[0]
    assert var.max() <= prior_max * (1 + 1e-9)
    centres = g.cell_centres()
    inside = (np.abs(centres[:, 0] - 6) < 4.5) & (np.abs(centres[:, 1] - 4) < 3)
    outside = (centres[:, 0] < -2) | (centres[:, 0] > 14) | (centres[:, 1] < -2)
    assert np.median(var.ravel()[inside]) < 0.05 * np.median(var.ravel()[outside])
    # smooth: neighbouring cells 5 cm apart differ by a small share of the prior
    jumps = max(np.abs(np.diff(var, axis=0)).max(), np.abs(np.diff(var, axis=1)).max())
    assert jumps < 0.15 * prior_max


def test_absurd_query_coordinates_are_refused_not_overflowed(fitted):
    # at 1e308 the kernel overflows into a confident wrong answer; at 1e12 it is the prior
    with pytest.raises(InputError, match=r"point 1 at \[1e\+308, 0.0\] is beyond 1e\+06 m"):
        fitted.predict_proba(np.array([[0.0, 0.0], [1e308, 0.0], [0.0, -2e6]]))
    assert np.isfinite(fitted.predict_proba(np.array([[9e5, 0.0]]))).all()


def test_tiles_on_threads_give_the_same_bits_and_a_consistent_cache():
    """``n_jobs`` threads compute a query's tiles: the same bits as one thread, the cache's byte
    count the sum of what it holds."""
    import copy

    from scenes import room_scans

    scans = room_scans(n_poses=12, n_beams=90, seed=5, pose_std=(0.03, 0.03, 0.01))
    one = GPOccupancyMap(quadrature_points=2, max_points=150, n_restarts=0).fit(scans)
    many = copy.deepcopy(one)
    many.n_jobs = 3
    one.state_.forget()
    many.state_.forget()
    X = np.random.default_rng(4).uniform(-4.5, 4.5, (3000, 2))
    a, b = one.predict(X), many.predict(X)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    state = many.state_
    assert state._gps and state._cached_bytes == sum(e.nbytes for e in state._gps.values())
    np.testing.assert_array_equal(many.predict(X)[0], a[0])  # from the cache
