"""Local GP: against a dense brute-force GP, closed-form LOO, marginal likelihood and its fit."""

import logging

import numpy as np
import pytest

from gpom.core.gp import LocalGP, jitter_reported, log_marginal_likelihood, optimize_hyperparameters
from gpom.kernels import GaussHermite, NeuralNetworkKernel, SquaredExponentialKernel
from reference import dense_gp, log_marginal_likelihood_dense, loo_by_refits, se_expected_naive

rng = np.random.default_rng(7)
MU = rng.uniform(-1.5, 1.5, size=(40, 2))
Y = np.where(np.hypot(*MU.T) > 1.0, 1.0, -1.0)
A = rng.normal(size=(40, 2, 2)) * 0.1
S = A @ A.swapaxes(-1, -2)
XQ = rng.uniform(-2, 2, size=(15, 2))


@pytest.mark.parametrize("kernel", [NeuralNetworkKernel(1.3, 0.8, 0.6), SquaredExponentialKernel()])
def test_zero_input_covariance_is_a_standard_gp(kernel):
    gp = LocalGP(kernel, 0.2).fit(MU, np.zeros_like(S), Y)
    mean, var = gp.predict(XQ)
    ref_mean, ref_var = dense_gp(kernel(MU), kernel(MU, XQ), kernel.diag(XQ), Y, 0.2)
    np.testing.assert_allclose(mean, ref_mean, atol=1e-9)
    np.testing.assert_allclose(var, ref_var, atol=1e-9)


def test_uncertain_inputs_use_the_expected_gram():
    kernel = SquaredExponentialKernel(1.0, 0.5)
    gp = LocalGP(kernel, 0.2).fit(MU, S, Y)
    mean, var = gp.predict(XQ)
    # the reference: Girard's closed form pair by pair (tests/reference.py), not kernel.expected
    K = se_expected_naive(MU, S, MU, S, 1.0, 0.5, symmetric=True)
    Ks = se_expected_naive(MU, S, XQ, np.zeros((len(XQ), 2, 2)), 1.0, 0.5)
    ref_mean, ref_var = dense_gp(K, Ks, np.ones(len(XQ)), Y, 0.2)
    np.testing.assert_allclose(mean, ref_mean, atol=1e-9)
    np.testing.assert_allclose(var, ref_var, atol=1e-9)
    # and the closed form itself against Monte Carlo for one pair and one input-to-test pair
    draws = np.random.default_rng(0)
    x0 = draws.multivariate_normal(MU[0], S[0], 400_000)
    x1 = draws.multivariate_normal(MU[1], S[1], 400_000)
    mc = np.exp(-0.5 * np.sum((x0 - x1) ** 2, axis=1) / 0.25)
    assert K[0, 1] == pytest.approx(mc.mean(), abs=4 * mc.std() / np.sqrt(len(mc)))
    mc = np.exp(-0.5 * np.sum((x0 - XQ[0]) ** 2, axis=1) / 0.25)
    assert Ks[0, 0] == pytest.approx(mc.mean(), abs=4 * mc.std() / np.sqrt(len(mc)))


def test_spread_inputs_nn_gp_is_the_dense_gp_of_its_expected_grams(monkeypatch):
    # the NN kernel's GP on spread inputs (its nodes computed once for the fit and every
    # prediction; compiled sums with gpom[fast]) against the dense GP of the grouped sums'
    # expected Gram and test covariances
    from gpom.kernels import quadrature

    kernel, rule = NeuralNetworkKernel(1.3, 10.0, 0.15), GaussHermite(2)
    Sw = S * 4.0  # up to 8 nodes an axis at this length scale
    gp = LocalGP(kernel, 0.2, rule).fit(MU, Sw, Y)
    mean, var = gp.predict(XQ)
    mean2, _ = gp.predict(XQ[:4])  # the kept nodes serve every prediction
    monkeypatch.setattr(quadrature, "FUSED", False)
    K = kernel.expected(MU, Sw, quadrature=rule)
    Ks = kernel.expected(MU, Sw, XQ, quadrature=rule)
    ref_mean, ref_var = dense_gp(K, Ks, kernel.diag(XQ), Y, 0.2)
    np.testing.assert_allclose(mean, ref_mean, atol=1e-9)
    np.testing.assert_allclose(var, ref_var, atol=1e-9)
    np.testing.assert_array_equal(mean2, mean[:4])
    if kernel.fuses_nodes:  # kept nodes of mixed counts
        assert len(np.unique(np.diff(gp.nodes_.offsets))) > 2


def test_loo_closed_form_equals_explicit_refits():
    kernel = NeuralNetworkKernel(1.0, 1.0, 0.5)
    quad = GaussHermite(3)
    gp = LocalGP(kernel, 0.3, quad).fit(MU, S, Y)
    mean, var = gp.loo()
    ref_mean, ref_var = loo_by_refits(kernel.expected(MU, S, quadrature=quad), Y, 0.3)
    np.testing.assert_allclose(mean, ref_mean, atol=1e-8)
    np.testing.assert_allclose(var, ref_var, atol=1e-8)


@pytest.mark.parametrize(
    "kernel",
    [NeuralNetworkKernel(1.3, 0.8, np.array([0.6, 0.9])), SquaredExponentialKernel(1.0, 0.5)],
    ids=["nn", "se"],
)
def test_marginal_likelihood_gradient_matches_finite_differences(kernel):
    quad = GaussHermite(3)
    noise = 0.25
    lml, grad = log_marginal_likelihood(
        kernel, noise, MU, S, Y, quadrature=quad, eval_gradient=True
    )
    theta = np.append(kernel.theta, np.log(noise))
    eps = 1e-6
    for i in range(len(theta)):
        step = np.zeros_like(theta)
        step[i] = eps
        vals = []
        for t in (theta + step, theta - step):
            k = kernel.with_theta(t[:-1])
            vals.append(log_marginal_likelihood(k, np.exp(t[-1]), MU, S, Y, quadrature=quad))
        assert grad[i] == pytest.approx((vals[0] - vals[1]) / (2 * eps), rel=1e-5, abs=1e-6)
    assert lml == pytest.approx(
        log_marginal_likelihood(kernel, noise, MU, S, Y, quadrature=quad), rel=1e-12
    )


def test_fitting_finds_a_likelihood_maximum_no_search_beats():
    kernel = NeuralNetworkKernel(1.0, 1.0, 3.0)
    quad = GaussHermite(2)
    before = log_marginal_likelihood(kernel, 0.8, MU, S, Y, quadrature=quad)
    fitted, noise, after = optimize_hyperparameters(
        kernel, 0.8, (0.05, 1.0), [(MU, S, Y)], quadrature=quad, n_restarts=4
    )
    # (with one restart it stops at l = 10, lml -53.9: the start l = 3 leads to a poorer
    # optimum; the restarts find l = 0.2, -43.0, which the random search below cannot beat)
    assert after > before + 1.0
    # the value it reports is the likelihood of what it returns, by the dense formula
    K = fitted.expected(MU, S, quadrature=quad)
    assert after == pytest.approx(log_marginal_likelihood_dense(K, Y, noise), rel=1e-9)

    def lml(theta):  # [log kernel values, log noise], by the dense formula
        k = kernel.with_theta(theta[:-1])
        return log_marginal_likelihood_dense(
            k.expected(MU, S, quadrature=quad), Y, np.exp(theta[-1])
        )

    best = np.append(fitted.theta, np.log(noise))
    bounds = np.vstack([kernel.bounds, np.log([0.05, 1.0])])
    # no step along any axis (inside the bounds) and no point of a random search does better
    # (independent of the optimiser: the dense formula at 100 points drawn within the bounds)
    for i in range(len(best)):
        for step in (-0.05, 0.05):
            t = best.copy()
            t[i] = np.clip(t[i] + step, *bounds[i])
            assert lml(t) <= after + 1e-6
    draws = np.random.default_rng(3).uniform(bounds[:, 0], bounds[:, 1], (100, len(best)))
    assert max(lml(t) for t in draws) < after


def test_starts_on_threads_find_what_they_find_one_after_another():
    kernel = NeuralNetworkKernel(1.0, 1.0, 3.0)
    quad = GaussHermite(2)
    found = [
        optimize_hyperparameters(
            kernel,
            0.8,
            (0.05, 1.0),
            [(MU, S, Y)],
            quadrature=quad,
            n_restarts=4,
            rng=np.random.default_rng(5),
            n_jobs=n_jobs,
        )
        for n_jobs in (1, 2, 5)
    ]
    for fitted, noise, lml in found[1:]:  # the same optimum, bit for bit
        np.testing.assert_array_equal(fitted.theta, found[0][0].theta)
        assert (noise, lml) == found[0][1:]


def test_fixed_noise_is_not_optimised():
    kernel = SquaredExponentialKernel(1.0, 1.0, variance_bounds="fixed")
    fitted, noise, _ = optimize_hyperparameters(kernel, 0.3, "fixed", [(MU, S, Y)], n_restarts=0)
    assert noise == 0.3
    assert fitted.variance == 1.0
    assert fitted.lengthscale != 1.0


def test_several_datasets_add_their_likelihoods():
    kernel = SquaredExponentialKernel(1.0, 1.0)
    half = len(Y) // 2
    parts = [(MU[:half], S[:half], Y[:half]), (MU[half:] + 50.0, S[half:], Y[half:])]
    fitted, noise, lml = optimize_hyperparameters(kernel, 0.3, (0.05, 1.0), parts, n_restarts=0)
    total = sum(log_marginal_likelihood(fitted, noise, *p) for p in parts)
    assert lml == pytest.approx(total, rel=1e-10)
    # far-apart parts are independent: the sum equals one joint GP on both (SE kernel)
    joint = log_marginal_likelihood(fitted, noise, np.r_[parts[0][0], parts[1][0]], S, Y)
    assert joint == pytest.approx(total, rel=1e-8)


def test_jitter_is_reported_once_with_its_size(caplog):
    # a smooth kernel on 40 points without noise: numerically singular, Cholesky fails
    kernel = SquaredExponentialKernel(1.0, 5.0)
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(kernel(MU))
    caplog.set_level(logging.INFO, logger="gpom.core.gp")
    LocalGP(kernel, 0.0).fit(MU, np.zeros_like(S), Y)
    jitter = [r for r in caplog.records if "jitter" in r.getMessage()]
    assert len(jitter) == 1 and jitter[0].levelno == logging.WARNING
    assert "1 covariance matrices" in jitter[0].getMessage()
    assert "1e-10 of the mean diagonal" in jitter[0].getMessage()
    # many factorisations in one block: one record that counts them all
    caplog.clear()
    with jitter_reported("five fits"):
        for _ in range(5):
            LocalGP(kernel, 0.0).fit(MU, np.zeros_like(S), Y)
    assert [r.getMessage().split(":")[0] for r in caplog.records] == ["five fits"]
    assert "5 covariance matrices" in caplog.records[0].getMessage()
    # a well-conditioned matrix says nothing
    caplog.clear()
    LocalGP(kernel, 0.3).fit(MU, S, Y)
    assert not caplog.records


def test_jitter_in_worker_threads_is_reported_once_by_the_block(caplog):
    from concurrent.futures import ThreadPoolExecutor

    from gpom.core.gp import jitter_collected

    kernel = SquaredExponentialKernel(1.0, 5.0)  # singular without noise (above)
    caplog.set_level(logging.INFO, logger="gpom.core.gp")

    def fit(_):
        with jitter_collected(rec):
            LocalGP(kernel, 0.0).fit(MU, np.zeros_like(S), Y)

    with jitter_reported("threaded fits") as rec:
        with ThreadPoolExecutor(3) as pool:
            list(pool.map(fit, range(6)))
    jitter = [r.getMessage() for r in caplog.records if "jitter" in r.getMessage()]
    assert len(jitter) == 1 and jitter[0].startswith("threaded fits: 6 covariance matrices")
