"""Point kernels: the NN kernel against eq. 4.29, PSD-ness, gradients, hyperparameter plumbing."""

import numpy as np
import pytest

from gpom.errors import InputError
from gpom.kernels import NeuralNetworkKernel, SquaredExponentialKernel
from reference import gram_naive, nn_kernel_naive

rng = np.random.default_rng(3)
X = rng.normal(size=(9, 2)) * 2
Y = rng.normal(size=(6, 2)) * 2


@pytest.mark.parametrize("lengthscale", [0.7, np.array([0.5, 2.0])])
def test_nn_kernel_matches_eq_4_29(lengthscale):
    k = NeuralNetworkKernel(1.7, 0.6, lengthscale)
    ref = gram_naive(lambda a, b: nn_kernel_naive(a, b, 1.7, 0.6, lengthscale), X, Y)
    np.testing.assert_allclose(k(X, Y), ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(k.diag(X), np.diag(k(X)), rtol=1e-12)


def test_nn_kernel_is_psd_and_not_translation_invariant():
    k = NeuralNetworkKernel(1.0, 1.0, 0.3)
    Z = rng.uniform(-3, 3, size=(60, 2))
    assert np.linalg.eigvalsh(k(Z)).min() > -1e-10
    assert np.abs(k(Z + 5.0) - k(Z)).max() > 1e-2


KERNELS = [
    NeuralNetworkKernel(1.2, 0.7, 0.8),
    NeuralNetworkKernel(1.2, 0.7, np.array([0.8, 1.3])),
    SquaredExponentialKernel(0.9, 0.6),
    SquaredExponentialKernel(0.9, np.array([0.6, 1.1])),
]


@pytest.mark.parametrize("kernel", KERNELS, ids=repr)
def test_gradients_match_finite_differences(kernel):
    _, dK = kernel(X, Y, eval_gradient=True)
    _, dd = kernel.diag(X, eval_gradient=True)
    eps = 1e-6
    for i in range(len(kernel.theta)):
        step = np.zeros_like(kernel.theta)
        step[i] = eps
        kp, km = kernel.with_theta(kernel.theta + step), kernel.with_theta(kernel.theta - step)
        np.testing.assert_allclose(dK[..., i], (kp(X, Y) - km(X, Y)) / (2 * eps), atol=1e-7)
        np.testing.assert_allclose(dd[..., i], (kp.diag(X) - km.diag(X)) / (2 * eps), atol=1e-7)


def test_closed_form_expected_se_gradient_matches_finite_differences():
    A = rng.normal(size=(len(X), 2, 2)) * 0.4
    S = A @ A.swapaxes(-1, -2)
    k = SquaredExponentialKernel(1.1, np.array([0.7, 1.2]))
    _, dK = k.expected(X, S, eval_gradient=True)
    eps = 1e-6
    for i in range(3):
        step = np.zeros(3)
        step[i] = eps
        fd = k.with_theta(k.theta + step).expected(X, S) - k.with_theta(k.theta - step).expected(
            X, S
        )
        np.testing.assert_allclose(dK[..., i], fd / (2 * eps), atol=1e-7)


def test_fixed_hyperparameters_drop_out_of_theta():
    k = NeuralNetworkKernel(2.0, 0.5, 0.3, variance_bounds="fixed")
    assert k.theta.shape == (2,)
    np.testing.assert_allclose(np.exp(k.theta), [0.5, 0.3])
    assert k.bounds.shape == (2, 2)
    _, dK = k(X, eval_gradient=True)
    assert dK.shape == (len(X), len(X), 2)
    k2 = k.with_theta(np.log([0.9, 0.4]))
    assert (k2.variance, k2.bias, k2.lengthscale) == (2.0, pytest.approx(0.9), pytest.approx(0.4))
    assert k.bias == 0.5  # with_theta returns a copy
    with pytest.raises(InputError, match="theta"):
        k.with_theta(np.zeros(3))
