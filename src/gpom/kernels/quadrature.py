"""Gauss-Hermite quadrature of kernel expectations over Gaussian inputs (paper step 5).

For ``x ~ N(mu, S)`` in 2D, ``E[g(x)] ~= sum_q w_q g(mu + chol(S) xi_q)`` with the tensor
product of probabilists' Hermite nodes ``xi_q`` and weights normalised to sum to one. The
expected kernel between two independent Gaussian inputs is the double sum over both node sets.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.polynomial.hermite_e import hermegauss

if TYPE_CHECKING:
    from gpom.kernels.base import Kernel

__all__ = ["GaussHermite", "chol2"]


def chol2(S: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors ``[..., 2, 2]`` of 2x2 PSD matrices, zero-safe (singular allowed)."""
    s11 = np.clip(S[..., 0, 0], 0.0, None)
    l11 = np.sqrt(s11)
    with np.errstate(divide="ignore", invalid="ignore"):
        l21 = np.where(l11 > 0, S[..., 1, 0] / np.where(l11 > 0, l11, 1.0), 0.0)
    l22 = np.sqrt(np.clip(S[..., 1, 1] - l21**2, 0.0, None))
    L = np.zeros(S.shape)
    L[..., 0, 0] = l11
    L[..., 1, 0] = l21
    L[..., 1, 1] = l22
    return L


@dataclass(frozen=True)
class GaussHermite:
    """Tensor-product Gauss-Hermite rule, ``n_points`` nodes per axis (``n_points**2`` in 2D)."""

    n_points: int = 3

    def rule(self) -> tuple[np.ndarray, np.ndarray]:
        """Nodes ``[Q, 2]`` and weights ``[Q]`` (summing to 1) for a standard 2D normal."""
        xi, w = hermegauss(self.n_points)
        w = w / w.sum()
        gx, gy = np.meshgrid(xi, xi, indexing="ij")
        nodes = np.column_stack([gx.ravel(), gy.ravel()])
        return nodes, np.outer(w, w).ravel()

    def nodes_of(self, mu: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nodes ``[Q, N, 2]`` of Gaussians ``mu [N, 2]``, ``S [N, 2, 2]``, and their weights."""
        xi, w = self.rule()
        L = chol2(S)  # [N, 2, 2]
        return mu[None, :, :] + np.einsum("nij,qj->qni", L, xi), w

    def expectation(
        self,
        kernel: Kernel,
        mu1: np.ndarray,
        S1: np.ndarray,
        mu2: np.ndarray | None = None,
        S2: np.ndarray | None = None,
        *,
        eval_gradient: bool = False,
    ):
        """See :meth:`gpom.kernels.base.Kernel.expected`."""
        mu1 = np.asarray(mu1, dtype=float)
        X, w = self.nodes_of(mu1, np.asarray(S1, dtype=float))
        if mu2 is None:
            return self._gram_symmetric(kernel, X, w, eval_gradient)
        mu2 = np.asarray(mu2, dtype=float)
        if S2 is None:
            Y, v = mu2[None], np.ones(1)
        else:
            Y, v = self.nodes_of(mu2, np.asarray(S2, dtype=float))
        m = mu2.shape[0]
        Yf = Y.reshape(-1, 2)  # all nodes of the second set, [R * M, 2]
        K, dK = 0.0, 0.0
        for q, wq in enumerate(w):  # one kernel call per node of the first set
            out = kernel(X[q], Yf, eval_gradient=eval_gradient)
            k = out[0] if eval_gradient else out
            K = K + wq * np.einsum("r,nrm->nm", v, k.reshape(len(k), len(v), m))
            if eval_gradient:
                dk = out[1].reshape(len(k), len(v), m, -1)
                dK = dK + wq * np.einsum("r,nrmp->nmp", v, dk)
        return (K, dK) if eval_gradient else K

    def _gram_symmetric(self, kernel: Kernel, X: np.ndarray, w: np.ndarray, eval_gradient: bool):
        n = X.shape[1]
        K, dK = np.zeros((n, n)), 0.0
        for q in range(len(w)):
            # nodes r >= q only: the (r, q) term is the transpose of the (q, r) term
            out = kernel(X[q], X[q:].reshape(-1, 2), eval_gradient=eval_gradient)
            k = (out[0] if eval_gradient else out).reshape(n, len(w) - q, n)
            off = w[q] * np.einsum("r,nrm->nm", w[q + 1 :], k[:, 1:])
            K += w[q] ** 2 * k[:, 0] + off + off.T
            if eval_gradient:
                dk = out[1].reshape(n, len(w) - q, n, -1)
                doff = w[q] * np.einsum("r,nrmp->nmp", w[q + 1 :], dk[:, 1:])
                dK = dK + w[q] ** 2 * dk[:, 0] + doff + doff.transpose(1, 0, 2)
        # The diagonal is the single expectation E[k(x_i, x_i)] of one variable (DESIGN.md).
        idx = np.arange(n)
        if eval_gradient:
            d, dd = self.expectation_diag(kernel, X, w, eval_gradient=True)
            K[idx, idx] = d
            dK[idx, idx, :] = dd
            return K, dK
        K[idx, idx] = self.expectation_diag(kernel, X, w)
        return K

    @staticmethod
    def expectation_diag(kernel: Kernel, X: np.ndarray, w: np.ndarray, eval_gradient: bool = False):
        """``E[k(x_i, x_i)]`` ``[N]`` from nodes ``X [Q, N, 2]`` and weights ``w [Q]``."""
        if not eval_gradient:
            return sum(wq * kernel.diag(X[q]) for q, wq in enumerate(w))
        d, dd = 0.0, 0.0
        for q, wq in enumerate(w):
            dq, ddq = kernel.diag(X[q], eval_gradient=True)
            d, dd = d + wq * dq, dd + wq * ddq
        return d, dd
