import warnings

import numpy as np
import pytest
from scipy.special import ndtr

from gpom.classifier import PLSC, Occupancy, classify
from gpom.errors import ConvergenceWarning, InputError, NotFittedError


def test_plsc_recovers_known_slope_and_offset():
    rng = np.random.default_rng(0)
    n = 200_000
    mean = rng.normal(0, 1.5, n)
    var = rng.uniform(0.01, 1.0, n)
    a, b = 2.5, -0.7  # the paper's form: Phi((a mu + b) / sqrt(1 + a^2 var))
    p = ndtr((a * mean + b) / np.sqrt(1 + a**2 * var))
    y = np.where(rng.random(n) < p, 1.0, -1.0)
    fit = PLSC().fit(mean, var, y)
    assert fit.a_ == pytest.approx(a, rel=0.06)  # ~3 standard errors at this n
    assert fit.b_ == pytest.approx(b, abs=0.05)
    assert fit.scale_ == pytest.approx(1 / fit.a_) and fit.offset_ == pytest.approx(
        -b / a, abs=0.02
    )
    np.testing.assert_allclose(fit.predict_proba(mean, var), p, atol=0.02)


def test_plsc_maximises_its_likelihood_against_a_grid():
    # overlapping classes: an interior optimum, which no point of a fine grid beats
    from reference import plsc_objective_naive

    rng = np.random.default_rng(2)
    mean = np.r_[rng.normal(-0.6, 0.8, 60), rng.normal(0.9, 0.8, 60)]
    var = rng.uniform(0.05, 0.5, 120)
    y = np.r_[-np.ones(60), np.ones(60)]
    fit = PLSC().fit(mean, var, y)
    best = plsc_objective_naive(fit.offset_, fit.scale_, mean, var, y)
    grid = [
        plsc_objective_naive(c, s, mean, var, y)
        for c in np.linspace(-1.0, 1.0, 41)
        for s in np.linspace(0.0, 2.0, 41)
    ]
    assert best >= max(grid) - 1e-6
    assert 0.05 < fit.scale_ < 2.0 and abs(fit.offset_) < 1.0  # interior: not held by a bound


def test_plsc_on_separable_data_is_the_step_limit_without_warnings():
    # separable: the paper's slope a runs off to infinity; here scale = 0 is a model of its own,
    # Phi((mu - offset) / sd), reached without touching a bound that decides the answer
    from reference import plsc_objective_naive

    rng = np.random.default_rng(4)
    mean = np.r_[rng.uniform(-2.0, -0.5, 50), rng.uniform(0.7, 2.0, 50)]
    var = rng.uniform(0.01, 0.05, 100)
    y = np.sign(mean)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = PLSC().fit(mean, var, y)
    assert fit.scale_ == 0.0 and fit.a_ == np.inf
    assert -0.5 < fit.offset_ < 0.7  # between the classes
    best = plsc_objective_naive(fit.offset_, 0.0, mean, var, y)
    for c, s in [(fit.offset_ - 0.05, 0.0), (fit.offset_ + 0.05, 0.0), (fit.offset_, 0.05)]:
        assert plsc_objective_naive(c, s, mean, var, y) < best
    p = fit.predict_proba(mean, var)
    assert np.all(p[y > 0] > 0.99) and np.all(p[y < 0] < 0.01)


def test_plsc_warns_when_a_bound_decides_the_fit():
    rng = np.random.default_rng(5)
    mean = rng.normal(2.0, 0.5, 200)  # the classes meet near mean = 2
    y = np.where(mean + rng.normal(0, 0.2, 200) > 2.0, 1.0, -1.0)
    with pytest.warns(ConvergenceWarning, match="offset"):
        fit = PLSC(offset_bounds=(-1.0, 1.0)).fit(mean, np.full(200, 0.01), y)
    assert fit.offset_ == pytest.approx(1.0)


def test_plsc_offset_fades_where_the_data_explain_nothing():
    # the offset weighted by rho = 1 - var / prior: at the prior (no data) p = 0.5 exactly,
    # with the data's full variance explained (var 0) the offset applies in full
    from reference import plsc_objective_naive

    rng = np.random.default_rng(6)
    prior = 2.0
    mean = np.r_[rng.normal(-0.3, 0.4, 300), rng.normal(0.6, 0.4, 300), np.zeros(200)]
    var = np.r_[rng.uniform(0.01, 0.5, 600), np.full(200, prior)]
    y = np.r_[-np.ones(300), np.ones(300), np.ones(150), -np.ones(50)]  # unseen: mostly hits
    fit = PLSC(prior_variance=prior).fit(mean, var, y)
    plain = PLSC().fit(mean, var, y)
    assert fit.predict_proba(np.zeros(1), np.full(1, prior))[0] == 0.5
    assert abs(plain.predict_proba(np.zeros(1), np.full(1, prior))[0] - 0.5) > 0.02  # offset
    c, s = fit.offset_, fit.scale_
    assert fit.predict_proba(np.ones(1), np.zeros(1))[0] == pytest.approx(
        ndtr((1 - c) / np.sqrt(s * s + 1e-12))
    )
    best = plsc_objective_naive(c, s, mean, var, y, prior)
    for dc, ds in [(-0.02, 0), (0.02, 0), (0, -0.02), (0, 0.02)]:
        if s + ds >= 0:
            assert plsc_objective_naive(c + dc, s + ds, mean, var, y, prior) <= best + 1e-6
    with pytest.raises(InputError, match="prior_variance"):
        PLSC(prior_variance=0.0).fit(mean, var, y)


def test_plsc_errors():
    with pytest.raises(NotFittedError):
        PLSC().predict_proba(np.zeros(2), np.zeros(2))
    with pytest.raises(InputError, match="both classes"):
        PLSC().fit(np.zeros(3), np.ones(3), np.ones(3))
    with pytest.raises(InputError, match="equal length"):
        PLSC().fit(np.zeros(3), np.ones(2), np.ones(3))


def test_classify_thresholds():
    p = np.array([0.0, 0.3, 0.31, 0.5, 0.69, 0.7, 1.0])
    expected = [Occupancy.FREE] * 2 + [Occupancy.UNSURE] * 3 + [Occupancy.OCCUPIED] * 2
    np.testing.assert_array_equal(classify(p, 0.3, 0.7), expected)
    with pytest.raises(InputError, match="thresholds"):
        classify(p, 0.7, 0.3)
