"""Slow, obvious implementations used as test oracles (loops, explicit inverses, Monte Carlo)."""

from __future__ import annotations

import math

import numpy as np


def nn_kernel_naive(x, y, variance, bias, lengthscale):
    """Rasmussen & Williams eq. 4.29 for one pair, with Sigma = diag(bias^2, l1^-2, ..., ld^-2)."""
    ls = np.broadcast_to(np.asarray(lengthscale, dtype=float), (len(x),))
    sigma = np.diag([bias**2, *(1 / ls**2)])
    xt, yt = np.array([1.0, *x]), np.array([1.0, *y])
    num = 2 * xt @ sigma @ yt
    den = math.sqrt((1 + 2 * xt @ sigma @ xt) * (1 + 2 * yt @ sigma @ yt))
    return variance * 2 / math.pi * math.asin(num / den)


def nn_pairs(kernel, x, y):
    """R&W eq. 4.29 written out for pairs of rows ``x[m], y[m]`` (any dimension, one length
    scale): the oracle's own neural-network kernel."""
    p = np.r_[kernel.bias**2, np.full(x.shape[1], kernel.lengthscale**-2)]
    xt = np.column_stack([np.ones(len(x)), x])
    yt = np.column_stack([np.ones(len(y)), y])
    num = 2 * np.einsum("md,d,md->m", xt, p, yt)
    den = np.sqrt(
        (1 + 2 * np.einsum("md,d,md->m", xt, p, xt)) * (1 + 2 * np.einsum("md,d,md->m", yt, p, yt))
    )
    return kernel.variance * 2 / np.pi * np.arcsin(num / den)


def se_expected_naive(mu1, S1, mu2, S2, variance, lengthscale, symmetric=False):
    """Girard's expected squared-exponential kernel, one pair at a time with explicit 2x2
    inverses and determinants: ``variance |I + L^-1 (S_i + S_j)|^-1/2 exp(-d^T (L + S_i +
    S_j)^-1 d / 2)``; with ``symmetric`` the diagonal is ``k(x, x) = variance``."""
    lam = np.diag(np.broadcast_to(np.asarray(lengthscale, dtype=float) ** 2, (2,)))
    K = np.empty((len(mu1), len(mu2)))
    for i in range(len(mu1)):
        for j in range(len(mu2)):
            if symmetric and i == j:
                K[i, j] = variance
                continue
            M = lam + S1[i] + S2[j]
            d = mu1[i] - mu2[j]
            K[i, j] = (
                variance
                * math.sqrt(np.linalg.det(lam) / np.linalg.det(M))
                * math.exp(-0.5 * d @ np.linalg.inv(M) @ d)
            )
    return K


def log_marginal_likelihood_dense(K, y, noise):
    """``log N(y; 0, K + noise^2 I)`` from an explicit inverse and a log-determinant."""
    C = K + noise**2 * np.eye(len(y))
    _, logdet = np.linalg.slogdet(C)
    return float(
        -0.5 * y @ np.linalg.inv(C) @ y - 0.5 * logdet - 0.5 * len(y) * math.log(2 * math.pi)
    )


def plsc_objective_naive(offset, scale, mean, var, y, prior_variance=None):
    """The PLSC's log predictive probability ``sum log Phi(z_i)``,
    ``z_i = y_i (mean_i - rho_i offset) / sqrt(scale^2 + var_i)`` with
    ``rho_i = min(max(1 - var_i / prior_variance, 0), 1)`` (1 without a prior), point by point
    (``Phi(z) = erfc(-z / sqrt 2) / 2``)."""
    total = 0.0
    for m, v, yi in zip(mean, var, y, strict=True):
        rho = 1.0 if prior_variance is None else min(max(1.0 - v / prior_variance, 0.0), 1.0)
        z = yi * (m - rho * offset) / math.sqrt(scale * scale + v)
        total += math.log(0.5 * math.erfc(-z / math.sqrt(2)))
    return total


def gram_naive(kernel_fn, X, Y):
    return np.array([[kernel_fn(x, y) for y in Y] for x in X])


def dense_gp(K, Ks, kss, y, noise):
    """Plain GP regression with an explicit inverse: mean and latent variance at test points."""
    Ki = np.linalg.inv(K + noise**2 * np.eye(len(y)))
    mean = Ks.T @ Ki @ y
    var = kss - np.einsum("nm,nk,km->m", Ks, Ki, Ks)
    return mean, var


def loo_by_refits(K, y, noise):
    """Leave-one-out predictive mean and variance of y_i, refitting without point i each time."""
    n = len(y)
    Kn = K + noise**2 * np.eye(n)
    mean, var = np.empty(n), np.empty(n)
    for i in range(n):
        keep = np.arange(n) != i
        Ki = np.linalg.inv(Kn[np.ix_(keep, keep)])
        k = Kn[keep, i]
        mean[i] = k @ Ki @ y[keep]
        var[i] = Kn[i, i] - k @ Ki @ k
    return mean, var


def monte_carlo_beam_point(pose, pose_cov, r, phi, sr, sphi, mount, fraction, n, seed=0):
    """Mean and covariance of a beam point by sampling the 5-D input ``n`` times."""
    rng = np.random.default_rng(seed)
    p = rng.multivariate_normal(pose, pose_cov, size=n)
    rr = fraction * (r + sr * rng.standard_normal(n))
    ph = phi + sphi * rng.standard_normal(n)
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    sx = p[:, 0] + c * mount[0] - s * mount[1]
    sy = p[:, 1] + s * mount[0] + c * mount[1]
    ang = p[:, 2] + mount[2] + ph
    pts = np.column_stack([sx + rr * np.cos(ang), sy + rr * np.sin(ang)])
    return pts.mean(axis=0), np.cov(pts.T)


def monte_carlo_beam_point_3d(pose, pose_cov, r, angles, sr, sa, mount, fraction, n, seed=0):
    """Mean and covariance of a 3-D beam point by sampling the 9-D input ``n`` times (rotations
    by scipy, independent of gpom's)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    p = rng.multivariate_normal(pose, pose_cov, size=n)
    rr = fraction * (r + sr * rng.standard_normal(n))
    az = angles[0] + sa * rng.standard_normal(n)
    el = angles[1] + sa * rng.standard_normal(n)
    u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    robot = Rotation.from_euler("ZYX", p[:, 5:2:-1])
    sensor = Rotation.from_euler("ZYX", mount[5:2:-1])
    local = mount[:3] + sensor.apply(rr[:, None] * u)
    pts = p[:, :3] + robot.apply(local)
    return pts.mean(axis=0), np.cov(pts.T)
