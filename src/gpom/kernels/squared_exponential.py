"""The squared-exponential kernel and its closed-form expectation over Gaussian inputs.

``k(x, x') = variance * exp(-1/2 (x - x')^T L^-1 (x - x'))`` with ``L = diag(l^2)``. For
independent ``x_i ~ N(mu_i, S_i)``, ``x_j ~ N(mu_j, S_j)`` (Girard 2004):
``E[k] = variance * |I + L^-1 (S_i + S_j)|^(-1/2) * exp(-1/2 d^T (L + S_i + S_j)^-1 d)``,
``d = mu_i - mu_j``. This closed form is the test oracle of the Gauss-Hermite quadrature.
"""

from __future__ import annotations

import numpy as np

from gpom.kernels.base import Bounds, Kernel

__all__ = ["SquaredExponentialKernel"]


class SquaredExponentialKernel(Kernel):
    """Stationary squared-exponential (RBF) kernel on 2-D or 3-D inputs.

    Parameters
    ----------
    variance : signal variance ``sf^2``.
    lengthscale : length scale ``l`` (a float, or one per axis ``[d]``) [m].
    *_bounds : ``(low, high)`` for the optimiser, or ``"fixed"``.
    """

    hyperparameter_names = ("variance", "lengthscale")

    def __init__(
        self,
        variance: float = 1.0,
        lengthscale: float | np.ndarray = 1.0,
        variance_bounds: Bounds = (0.1, 10.0),
        lengthscale_bounds: Bounds = (0.05, 10.0),
    ) -> None:
        self.variance = variance
        self.lengthscale = lengthscale
        self.variance_bounds = variance_bounds
        self.lengthscale_bounds = lengthscale_bounds

    def quadrature_scale(self) -> float:
        """The shortest length scale (quadrature is only a check here: the closed form is exact)."""
        return float(np.min(self.lengthscale))

    def _lam(self, dim: int = 2) -> np.ndarray:
        return np.broadcast_to(np.asarray(self.lengthscale, dtype=float) ** 2, (dim,))

    def _reduce_lengthscale(self, g: np.ndarray) -> np.ndarray:
        """Per-axis log-lengthscale gradients ``[..., d]`` -> the declared shape."""
        return g.sum(axis=-1, keepdims=True) if np.ndim(self.lengthscale) == 0 else g

    def _gram(self, X: np.ndarray, Y: np.ndarray, eval_gradient: bool):
        lam = self._lam(X.shape[1])
        diff2 = (X[:, None, :] - Y[None, :, :]) ** 2 / lam  # [N, M, d]
        K = self.variance * np.exp(-0.5 * diff2.sum(axis=-1))
        if not eval_gradient:
            return K
        dl = self._reduce_lengthscale(K[..., None] * diff2)
        return K, np.concatenate([K[..., None], dl], axis=-1)

    def _diag(self, X: np.ndarray, eval_gradient: bool):
        d = np.full(len(X), float(self.variance))
        if not eval_gradient:
            return d
        n_l = np.size(self.lengthscale)
        return d, np.column_stack([d, np.zeros((len(X), n_l))])

    def expected(
        self, mu1, S1, mu2=None, S2=None, *, eval_gradient=False, quadrature=None, nodes=None
    ):
        """Closed-form expected covariance; see :meth:`gpom.kernels.base.Kernel.expected`.

        ``quadrature`` and ``nodes`` are ignored: the closed form is exact.
        """
        mu1, S1 = np.asarray(mu1, dtype=float), np.asarray(S1, dtype=float)
        symmetric = mu2 is None
        if symmetric:
            mu2, S2 = mu1, S1
        mu2 = np.asarray(mu2, dtype=float)
        dim = mu1.shape[1]
        S2 = np.zeros((len(mu2), dim, dim)) if S2 is None else np.asarray(S2, dtype=float)
        lam = self._lam(dim)
        if dim != 2:
            return self._expected_nd(mu1, S1, mu2, S2, lam, symmetric, eval_gradient)
        # M = L + S_i + S_j, explicit 2x2 inverse and determinant
        m11 = lam[0] + S1[:, None, 0, 0] + S2[None, :, 0, 0]
        m22 = lam[1] + S1[:, None, 1, 1] + S2[None, :, 1, 1]
        m12 = S1[:, None, 0, 1] + S2[None, :, 0, 1]
        det = m11 * m22 - m12**2
        i11, i22, i12 = m22 / det, m11 / det, -m12 / det
        dx = mu1[:, None, 0] - mu2[None, :, 0]
        dy = mu1[:, None, 1] - mu2[None, :, 1]
        q = i11 * dx**2 + 2.0 * i12 * dx * dy + i22 * dy**2
        K = self.variance * np.sqrt(lam[0] * lam[1] / det) * np.exp(-0.5 * q)
        if symmetric:  # single expectation on the diagonal: k(x, x) = variance exactly
            np.fill_diagonal(K, self.variance)
        if not eval_gradient:
            return K
        # dlog K / dlog l_d = 1 - lam_d (M^-1)_dd + lam_d ((M^-1 d)_d)^2
        vx = i11 * dx + i12 * dy
        vy = i12 * dx + i22 * dy
        g = np.stack(
            [1.0 - lam[0] * i11 + lam[0] * vx**2, 1.0 - lam[1] * i22 + lam[1] * vy**2], axis=-1
        )
        if symmetric:
            idx = np.arange(len(mu1))
            g[idx, idx, :] = 0.0
        dK = np.concatenate([K[..., None], self._reduce_lengthscale(K[..., None] * g)], axis=-1)
        return K, dK[..., self._free_mask()]

    def _expected_nd(self, mu1, S1, mu2, S2, lam, symmetric, eval_gradient):
        """The closed form in any dimension, by batched inverses (3-D)."""
        M = np.diag(lam) + S1[:, None] + S2[None, :]  # [N, M, d, d]
        inv = np.linalg.inv(M)
        d = mu1[:, None, :] - mu2[None, :, :]
        v = np.einsum("nmij,nmj->nmi", inv, d)
        q = np.einsum("nmi,nmi->nm", d, v)
        K = self.variance * np.sqrt(np.prod(lam) / np.linalg.det(M)) * np.exp(-0.5 * q)
        if symmetric:
            np.fill_diagonal(K, self.variance)
        if not eval_gradient:
            return K
        diag_inv = np.diagonal(inv, axis1=-2, axis2=-1)
        g = 1.0 - lam * diag_inv + lam * v**2
        if symmetric:
            idx = np.arange(len(mu1))
            g[idx, idx, :] = 0.0
        dK = np.concatenate([K[..., None], self._reduce_lengthscale(K[..., None] * g)], axis=-1)
        return K, dK[..., self._free_mask()]
