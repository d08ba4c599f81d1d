"""Gauss-Hermite quadrature of kernel expectations over Gaussian inputs (paper step 5).

For ``x ~ N(mu, S)`` in 2D, ``E[g(x)] ~= sum_q w_q g(mu + chol(S) xi_q)`` with the tensor
product of probabilists' Hermite nodes ``xi_q`` and weights normalised to sum to one. The
expected kernel between two independent Gaussian inputs is the double sum over both node sets.

Inputs whose standard deviation is at most ``point_std`` along every axis are treated as points
(one node, weight 1): the rule's error for them is ``O(point_std^2 / l^2)`` relative, and exactly
zero for a zero covariance. Accurate sensors with well-known poses give many such inputs, and each
costs one node instead of ``n_points^2``, where they are most of a set; where most inputs are
spread, every input gets the full rule, so that all have the same nodes and the expectation is a
reshape and two weighted sums instead of a sparse product.

All nodes of a set are laid out flat, ``X [T, 2]`` with weights ``w [T]`` and the index of the
input each belongs to, ``owner [T]``; with the sparse ``W[t, owner_t] = w_t``, the expected Gram
matrix is ``W1^T k(X1, X2) W2``, evaluated in row blocks to bound memory.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.polynomial.hermite_e import hermegauss
from scipy import sparse

if TYPE_CHECKING:
    from gpom.kernels.base import Kernel

__all__ = ["GaussHermite", "NodeSet", "chol2"]

_BLOCK = 2_000_000  # kernel entries (times gradient components) evaluated at once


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


@functools.lru_cache(maxsize=16)
def _rule(n_points: int) -> tuple[np.ndarray, np.ndarray]:
    xi, w = hermegauss(n_points)
    w = w / w.sum()
    gx, gy = np.meshgrid(xi, xi, indexing="ij")
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    weights = np.outer(w, w).ravel()
    nodes.flags.writeable = weights.flags.writeable = False  # shared: read only
    return nodes, weights


@dataclass(frozen=True)
class NodeSet:
    """Quadrature nodes of a set of ``n`` Gaussian inputs, laid out flat."""

    X: np.ndarray  # [T, 2]
    w: np.ndarray  # [T]
    owner: np.ndarray  # [T], input index of each node
    n: int

    def weights_matrix(self) -> sparse.csr_matrix:
        """``W [T, n]`` with ``W[t, owner_t] = w_t``."""
        T = len(self.w)
        return sparse.csr_matrix((self.w, (np.arange(T), self.owner)), shape=(T, self.n))

    @property
    def per_input(self) -> int:
        """``Q`` when every input has the same ``Q`` nodes, in input order (``owner`` is
        ``repeat(arange(n), Q)`` and the weights repeat), else 0."""
        T = len(self.w)
        if self.n == 0 or T % self.n:
            return 0
        q = T // self.n
        if not np.array_equal(self.owner, np.repeat(np.arange(self.n), q)):
            return 0
        if q > 1 and not np.array_equal(self.w, np.tile(self.w[:q], self.n)):
            return 0
        return q

    @property
    def is_points(self) -> bool:
        """True when every input is its own single node, in order (``W`` is the identity)."""
        return len(self.w) == self.n and bool(np.all(self.owner == np.arange(self.n)))

    @classmethod
    def points(cls, X: np.ndarray) -> NodeSet:
        """Deterministic inputs: one node each."""
        return cls(X, np.ones(len(X)), np.arange(len(X)), len(X))


@dataclass(frozen=True)
class GaussHermite:
    """Tensor-product Gauss-Hermite rule, ``n_points`` nodes per axis (``n_points**2`` in 2D).

    ``point_std``: inputs with a standard deviation at most this along every axis [m] are
    treated as points (one node).
    """

    n_points: int = 3
    point_std: float = 1e-3

    def rule(self) -> tuple[np.ndarray, np.ndarray]:
        """Nodes ``[Q, 2]`` and weights ``[Q]`` (summing to 1) for a standard 2D normal."""
        return _rule(self.n_points)

    def nodes_of(self, mu: np.ndarray, S: np.ndarray) -> NodeSet:
        """The quadrature nodes of Gaussians ``mu [N, 2]``, ``S [N, 2, 2]``."""
        mu, S = np.asarray(mu, dtype=float), np.asarray(S, dtype=float)
        n = len(mu)
        # largest eigenvalue of each 2x2 covariance
        tr, det = S[:, 0, 0] + S[:, 1, 1], S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] ** 2
        lam_max = 0.5 * tr + np.sqrt(np.clip(0.25 * tr**2 - det, 0.0, None))
        spread = np.flatnonzero(lam_max > self.point_std**2)
        if spread.size == 0:  # every input a point (accurate sensors, known poses)
            return NodeSet.points(mu)
        point = np.flatnonzero(lam_max <= self.point_std**2)
        if point.size <= spread.size:  # mostly spread: every input its full rule, laid out
            spread, point = np.arange(n), point[:0]  # uniformly (a point's nodes coincide)
        xi, w = self.rule()
        L = chol2(S[spread])  # [K, 2, 2]
        Xs = mu[spread][:, None, :] + np.einsum("kij,qj->kqi", L, xi)  # [K, Q, 2]
        X = np.concatenate([mu[point], Xs.reshape(-1, 2)])
        weights = np.concatenate([np.ones(len(point)), np.tile(w, len(spread))])
        owner = np.concatenate([point, np.repeat(spread, len(w))])
        return NodeSet(X, weights, owner, n)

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
        a = self.nodes_of(mu1, S1)
        if mu2 is None:
            b = a
        elif S2 is None:
            b = NodeSet.points(np.asarray(mu2, dtype=float))
        else:
            b = self.nodes_of(mu2, S2)
        K, dK = self._reduce(kernel, a, b, eval_gradient)
        if mu2 is None:
            # The diagonal is the single expectation E[k(x_i, x_i)] of one variable (DESIGN.md).
            idx = np.arange(a.n)
            if eval_gradient:
                K[idx, idx], dK[idx, idx, :] = self.expectation_diag(kernel, a, True)
            else:
                K[idx, idx] = self.expectation_diag(kernel, a)
        return (K, dK) if eval_gradient else K

    @staticmethod
    def _reduce(kernel: Kernel, a: NodeSet, b: NodeSet, eval_gradient: bool):
        """``W_a^T k(X_a, X_b) W_b`` (and the same for each gradient component).

        When ``a is b`` only the blocks on and above the diagonal are evaluated: the rest is
        their transpose.
        """
        if a.is_points and b.is_points:  # deterministic inputs: the plain kernel
            out = kernel(a.X, b.X, eval_gradient=eval_gradient)
            return out if eval_gradient else (out, None)
        symmetric = a is b
        n_par = len(kernel.theta) if eval_gradient else 0
        qa, qb = a.per_input, b.per_input
        if qa and qb:  # the same nodes for every input: sums over a reshape, no sparse product
            return GaussHermite._reduce_uniform(kernel, a, b, qa, qb, symmetric, n_par)
        Wa, Wb = a.weights_matrix(), b.weights_matrix()
        K = np.zeros((a.n, b.n))
        dK = np.zeros((a.n, b.n, n_par)) if eval_gradient else None
        rows = max(1, _BLOCK // (len(b.w) * (1 + n_par)))
        for lo in range(0, len(a.w), rows):
            hi = lo + rows
            start = lo if symmetric else 0
            out = kernel(a.X[lo:hi], b.X[start:], eval_gradient=eval_gradient)
            parts = [out[0] if eval_gradient else out]
            parts += [out[1][..., p] for p in range(n_par)]
            left, right = Wa[lo:hi].T, Wb[start:].T  # [n_a, rows], [n_b, T_b - start]
            for target, k in zip([K] + [dK[..., p] for p in range(n_par)], parts, strict=True):
                block = left @ (right @ k.T).T
                if symmetric:  # the block's own square counts once, the rest twice
                    off = block - left @ (Wb[lo:hi].T @ k[:, : hi - lo].T).T
                    block = block + off.T
                target += block
        return K, dK

    @staticmethod
    def _reduce_uniform(
        kernel: Kernel, a: NodeSet, b: NodeSet, qa: int, qb: int, symmetric: bool, n_par: int
    ):
        """:meth:`_reduce` for node sets with ``qa`` and ``qb`` nodes per input."""
        wa, wb = a.w[:qa], b.w[:qb]
        K = np.zeros((a.n, b.n))
        dK = np.zeros((a.n, b.n, n_par)) if n_par else None
        step = max(1, _BLOCK // (len(b.w) * (1 + n_par) * qa))  # inputs of a per block
        for i0 in range(0, a.n, step):
            i1 = min(i0 + step, a.n)
            j0 = i0 if symmetric else 0
            out = kernel(a.X[i0 * qa : i1 * qa], b.X[j0 * qb :], eval_gradient=n_par > 0)
            parts = [out[0] if n_par else out]
            parts += [out[1][..., p] for p in range(n_par)]
            targets = [K] + [dK[..., p] for p in range(n_par)]
            for target, k in zip(targets, parts, strict=True):
                if k.flags.f_contiguous:  # the compiled kernel's column order: no copy
                    kt = k.T.reshape(-1, qb, i1 - i0, qa) @ wa  # [B, qb, A]
                    block = np.einsum("bra,r->ab", kt, wb)
                else:
                    kk = np.ascontiguousarray(k).reshape(i1 - i0, qa, -1, qb) @ wb  # [A, qa, B]
                    block = np.einsum("aqb,q->ab", kk, wa)
                target[i0:i1, j0:] += block
                if symmetric:  # the block's own square counts once; mirror the rest
                    target[i1:, i0:i1] += block[:, i1 - i0 :].T
        return K, dK

    @staticmethod
    def expectation_diag(kernel: Kernel, nodes: NodeSet, eval_gradient: bool = False):
        """``E[k(x_i, x_i)]`` ``[n]`` of each input, from its own nodes."""
        if not eval_gradient:
            return np.bincount(nodes.owner, nodes.w * kernel.diag(nodes.X), minlength=nodes.n)
        d, dd = kernel.diag(nodes.X, eval_gradient=True)
        out = np.bincount(nodes.owner, nodes.w * d, minlength=nodes.n)
        grads = [
            np.bincount(nodes.owner, nodes.w * dd[:, p], minlength=nodes.n)
            for p in range(dd.shape[1])
        ]
        return out, np.column_stack(grads) if grads else np.zeros((nodes.n, 0))
