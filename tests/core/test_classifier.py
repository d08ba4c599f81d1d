import warnings

import numpy as np
import pytest
from scipy.special import ndtr

from gpom.core.classifier import PLSC, Occupancy, classify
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


def test_beta_calibration_is_the_logistic_regression_of_scikit_learn():
    from sklearn.linear_model import LogisticRegression

    from gpom.core.classifier import beta_calibration, beta_features

    rng = np.random.default_rng(3)
    q = rng.beta(0.7, 0.7, 5000)
    truth = 1 / (1 + np.exp(-(2.2 * np.log(q) - 0.6 * np.log1p(-q) + 0.4)))
    occupied = rng.random(5000) < truth
    a, b, c = beta_calibration(q, occupied)
    ref = LogisticRegression(C=np.inf, tol=1e-10, max_iter=10_000)
    ref.fit(beta_features(q)[:, :2], occupied)
    np.testing.assert_allclose([a, b, c], [*ref.coef_[0], ref.intercept_[0]], rtol=1e-3)


def test_plsc_recalibration_mends_an_s_shaped_probit_and_keeps_the_ranking():
    from gpom.evaluation import calibration_scores, roc_auc_score

    rng = np.random.default_rng(4)

    def draw(n):  # occupancy far sharper than the probit of mean and variance can say
        mean, var = rng.normal(0, 1.0, n), rng.uniform(0.01, 0.5, n)
        q = ndtr(mean / np.sqrt(0.3 + var))
        p = 1 / (1 + np.exp(-3.0 * (np.log(q) - np.log1p(-q)) - 0.8))
        return mean, var, np.where(rng.random(n) < p, 1.0, -1.0)

    fit_on, test = draw(4000), draw(20_000)
    plain = PLSC(recalibrate=False).fit(*fit_on)
    beta = PLSC(recalibrate=True).fit(*fit_on)
    assert not np.allclose(beta.beta_, [1, 1, 0])
    occupied = test[2] > 0
    p_plain, p_beta = plain.predict_proba(*test[:2]), beta.predict_proba(*test[:2])
    ece_plain = calibration_scores(occupied, p_plain)["ece"]
    ece_beta = calibration_scores(occupied, p_beta)["ece"]
    assert ece_beta < 0.02 < ece_plain
    assert roc_auc_score(occupied, p_beta) == pytest.approx(roc_auc_score(occupied, p_plain))
    # on data the probit fits, the recalibration stays near the identity
    mean, var = rng.normal(0, 1.5, 20_000), rng.uniform(0.01, 1.0, 20_000)
    p = ndtr((mean - 0.2) / np.sqrt(0.16 + var))
    y = np.where(rng.random(20_000) < p, 1.0, -1.0)
    np.testing.assert_allclose(PLSC(recalibrate=True).fit(mean, var, y).beta_, [1, 1, 0], atol=0.1)


def test_recalibration_fades_where_no_data_inform():
    rng = np.random.default_rng(5)
    prior = 2.0
    mean, var = rng.normal(0, 1.0, 4000), rng.uniform(0.01, 0.3, 4000)
    q = ndtr(mean / np.sqrt(0.3 + var))
    p = 1 / (1 + np.exp(-3.0 * (np.log(q) - np.log1p(-q)) - 1.5))  # middling: mostly hits
    y = np.where(rng.random(4000) < p, 1.0, -1.0)
    faded = PLSC(recalibrate=True, unseen_variance=prior).fit(mean, var, y)
    everywhere = PLSC(recalibrate=True).fit(mean, var, y)
    probit = PLSC().fit(mean, var, y)
    unseen = (np.zeros(1), np.full(1, prior))
    # where the data explain nothing the faded map keeps the probit's probability
    assert faded.predict_proba(*unseen)[0] == pytest.approx(probit.predict_proba(*unseen)[0])
    assert everywhere.predict_proba(*unseen)[0] > probit.predict_proba(*unseen)[0] + 0.1
    # where they explain it all, the calibration applies in full
    from scipy.special import expit

    from gpom.core.classifier import beta_log_odds

    seen = (np.full(1, faded.offset_), np.zeros(1))  # the probit says 0.5 here
    full = expit(beta_log_odds(faded.beta_, np.array([0.5]), 1.0))[0]
    assert faded.predict_proba(*seen)[0] == pytest.approx(full, rel=1e-9)
    assert full > 0.55  # middling predictions are mostly hits: lifted
