import numpy as np
import pytest
from scipy.special import ndtr

from gpom.classifier import PLSC, Occupancy, classify
from gpom.errors import InputError, NotFittedError


def test_plsc_recovers_known_slope_and_offset():
    rng = np.random.default_rng(0)
    n = 200_000
    mean = rng.normal(0, 1.5, n)
    var = rng.uniform(0.01, 1.0, n)
    a, b = 2.5, -0.7
    p = ndtr((a * mean + b) / np.sqrt(1 + a**2 * var))
    y = np.where(rng.random(n) < p, 1.0, -1.0)
    fit = PLSC().fit(mean, var, y)
    assert fit.a_ == pytest.approx(a, rel=0.06)  # ~3 standard errors at this n
    assert fit.b_ == pytest.approx(b, abs=0.05)
    np.testing.assert_allclose(fit.predict_proba(mean, var), p, atol=0.02)


def test_plsc_maximises_the_loo_likelihood_against_a_grid():
    # overlapping classes: an interior optimum, which no point of a fine grid beats
    from reference import plsc_objective_naive

    rng = np.random.default_rng(2)
    mean = np.r_[rng.normal(-0.6, 0.8, 60), rng.normal(0.9, 0.8, 60)]
    var = rng.uniform(0.05, 0.5, 120)
    y = np.r_[-np.ones(60), np.ones(60)]
    fit = PLSC().fit(mean, var, y)
    best = plsc_objective_naive(fit.a_, fit.b_, mean, var, y)
    grid = [
        plsc_objective_naive(a, b, mean, var, y)
        for a in np.linspace(0.2, 6.0, 30)
        for b in np.linspace(-2.0, 2.0, 21)
    ]
    assert best >= max(grid) - 1e-6
    assert 0.2 < fit.a_ < 6.0 and abs(fit.b_) < 2.0  # interior: not held by a bound


def test_plsc_on_separable_data_saturates_at_its_bound():
    # perfectly separable: the likelihood grows with the slope, so the fit runs to the bound
    # and no further (a low bound other than the default: the objective is still steep there)
    from reference import plsc_objective_naive

    mean = np.array([-2.0, -1.0, 1.0, 2.0])
    var = np.full(4, 0.01)
    fit = PLSC(a_bounds=(1e-2, 3.0)).fit(mean, var, np.sign(mean))
    assert fit.a_ == pytest.approx(3.0, rel=1e-6)
    assert plsc_objective_naive(2.9, fit.b_, mean, var, np.sign(mean)) < plsc_objective_naive(
        fit.a_, fit.b_, mean, var, np.sign(mean)
    )
    p = fit.predict_proba(mean, var)
    assert np.all(p[mean > 0] > 0.99) and np.all(p[mean < 0] < 0.01)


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
