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


def test_plsc_stays_bounded_on_separable_data():
    mean = np.array([-2.0, -1.0, 1.0, 2.0])
    fit = PLSC().fit(mean, np.full(4, 0.01), np.sign(mean))
    assert fit.a_ <= 50.0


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
