"""The neural-network covariance function (Williams 1998; Rasmussen & Williams eq. 4.29).

``k(x, x') = variance * (2/pi) * asin(2 xt^T P xt' / sqrt((1 + 2 xt^T P xt)(1 + 2 xt'^T P xt')))``
with ``xt = (1, x)`` and ``P = diag(bias^2, 1/l_1^2, ..., 1/l_d^2)`` (d = 2 or 3). It is not
translation invariant: gpom evaluates it in coordinates local to each tile's centre. It has no
closed-form expectation over Gaussian inputs, so :meth:`expected` uses Gauss-Hermite quadrature.
"""

from __future__ import annotations

import math

import numpy as np

from gpom.kernels import _arcsine
from gpom.kernels._arcsine import (
    COMPILED,
    arcsine_expected,
    arcsine_gram,
    arcsine_gram_gradient,
)
from gpom.kernels.base import Bounds, Kernel

__all__ = ["NeuralNetworkKernel", "kernel_code"]


def kernel_code() -> str:
    """Which code computes the NN kernel's Gram matrices here: ``"numba X.Y"`` (compiled,
    ``gpom[fast]``) or ``"numpy"``."""
    return f"numba {_arcsine.numba.__version__}" if COMPILED else "numpy"


class NeuralNetworkKernel(Kernel):
    """Non-stationary neural-network (arcsine) kernel on 2-D or 3-D inputs.

    Parameters
    ----------
    variance : signal variance ``sf^2``.
    bias : standard deviation ``s0`` of the bias weight (``P[0, 0] = bias^2``).
    lengthscale : length scale ``l`` (a float, or one per axis ``[d]``) [m].
    *_bounds : ``(low, high)`` for the optimiser, or ``"fixed"``.
    """

    hyperparameter_names = ("variance", "bias", "lengthscale")
    fuses_nodes = COMPILED

    def __init__(
        self,
        variance: float = 1.0,
        bias: float = 1.0,
        lengthscale: float | np.ndarray = 1.0,
        variance_bounds: Bounds = (0.1, 10.0),
        bias_bounds: Bounds = (0.01, 10.0),
        lengthscale_bounds: Bounds = (0.05, 10.0),
    ) -> None:
        self.variance = variance
        self.bias = bias
        self.lengthscale = lengthscale
        self.variance_bounds = variance_bounds
        self.bias_bounds = bias_bounds
        self.lengthscale_bounds = lengthscale_bounds

    def _p(self, dim: int = 2) -> np.ndarray:
        """``diag(P) [1 + dim]``: bias^2, then 1 / l^2 per axis."""
        p = np.empty(1 + dim)
        p[0] = self.bias**2
        p[1:] = 1.0 / np.asarray(self.lengthscale, dtype=float) ** 2
        return p

    def quadrature_scale(self) -> float:
        """``min(l) sqrt(1 + 2 bias^2)``: near its frame's origin the kernel's correlation between
        ``x`` and ``x + d`` falls with ``|d|^2 / (l^2 (1 + 2 bias^2))``."""
        scale = self.lengthscale
        shortest = float(scale) if np.ndim(scale) == 0 else float(np.min(scale))
        return shortest * math.sqrt(1.0 + 2.0 * self.bias**2)

    def _gram(self, X: np.ndarray, Y: np.ndarray, eval_gradient: bool):
        p = self._p(X.shape[1])
        Xs, Ys = X * np.sqrt(p[1:]), Y * np.sqrt(p[1:])
        if eval_gradient:
            per_axis = np.ndim(self.lengthscale) > 0
            if COMPILED and X.shape[1] == 2:
                return arcsine_gram_gradient(Xs, Ys, p[0], self.variance, per_axis, Y is X)
            return _gradient_numpy(Xs, Ys, p[0], self.variance, per_axis)
        # prediction's hot path: one [N, M] array, compiled if it can be
        bx = 1.0 + 2.0 * (p[0] + np.einsum("nd,nd->n", Xs, Xs))  # 1 + 2 xt^T P xt
        by = 1.0 + 2.0 * (p[0] + np.einsum("nd,nd->n", Ys, Ys))
        scale = self.variance * 2.0 / np.pi
        return arcsine_gram(Xs, Ys, p[0], 2.0 / np.sqrt(bx), 1.0 / np.sqrt(by), scale, Y is X)

    def node_expectation(self, A, B, symmetric: bool) -> np.ndarray | None:
        """See :meth:`gpom.kernels.base.Kernel.node_expectation`: the compiled loop
        (:func:`~gpom.kernels._arcsine.arcsine_expected`), or None without numba."""
        if not COMPILED:
            return None
        p = self._p(A.X.shape[1])
        As, Bs = A.X * np.sqrt(p[1:]), B.X * np.sqrt(p[1:])
        ba = 1.0 + 2.0 * (p[0] + np.einsum("nd,nd->n", As, As))  # 1 + 2 xt^T P xt
        bb = 1.0 + 2.0 * (p[0] + np.einsum("nd,nd->n", Bs, Bs))
        scale = self.variance * 2.0 / np.pi
        return arcsine_expected(
            As,
            A.w,
            A.offsets,
            Bs,
            B.w,
            B.offsets,
            p[0],
            2.0 / np.sqrt(ba),
            1.0 / np.sqrt(bb),
            scale,
            symmetric,
        )

    def _diag(self, X: np.ndarray, eval_gradient: bool):
        p = self._p(X.shape[1])
        b = p[0] + (X * X) @ p[1:]  # xt^T P xt
        u = 2.0 * b / (1.0 + 2.0 * b)
        d = self.variance * (2.0 / np.pi) * np.arcsin(u)
        if not eval_gradient:
            return d
        Xt = np.column_stack([np.ones(len(X)), X])
        # u = 2b / (1 + 2b): du/db = 2 / (1 + 2b)^2, db/dlog p_d = xt_d^2 p_d
        dk_du = self.variance * (2.0 / np.pi) / np.sqrt(1.0 - u**2)
        dlogp = (dk_du * 2.0 / (1.0 + 2.0 * b) ** 2)[:, None] * Xt**2 * p
        return d, self._chain(d, dlogp)

    def _chain(self, K: np.ndarray, dlogp: np.ndarray) -> np.ndarray:
        """Gradients w.r.t. (log variance, log bias, log lengthscale[s]) from d/dlog p."""
        grads = [K[..., None], 2.0 * dlogp[..., :1]]  # p0 = bias^2
        if np.ndim(self.lengthscale) == 0:
            grads.append(-2.0 * dlogp[..., 1:].sum(axis=-1, keepdims=True))  # p_d = l^-2
        else:
            grads.append(-2.0 * dlogp[..., 1:])
        return np.concatenate(grads, axis=-1)


def _gradient_numpy(Xs: np.ndarray, Ys: np.ndarray, bias2: float, variance: float, per_axis: bool):
    """``K [N, M]`` and ``dK/dlog(variance, bias, lengthscale[s]) [N, M, P]`` of inputs already
    divided by the length scales (numpy; :func:`arcsine_gram_gradient` is the compiled twin)."""
    qx = np.einsum("nd,nd->n", Xs, Xs)  # x^T P_x x, without the bias term
    qy = np.einsum("nd,nd->n", Ys, Ys)
    bx = 1.0 + 2.0 * (bias2 + qx)  # 1 + 2 xt^T P xt
    by = 1.0 + 2.0 * (bias2 + qy)
    inv_sqrt_d = np.outer(1.0 / np.sqrt(bx), 1.0 / np.sqrt(by))
    cross = Xs @ Ys.T  # xt^T P yt - bias^2
    u = (2.0 * (bias2 + cross)) * inv_sqrt_d
    np.clip(u, -1.0, 1.0, out=u)
    K = (variance * 2.0 / np.pi) * np.arcsin(u)
    dk_du = (variance * 2.0 / np.pi) / np.sqrt(np.clip(1.0 - u * u, 1e-300, None))
    # du/dp_d = 2 xt_d yt_d / sqrt(D) - u (xt_d^2 / bx + yt_d^2 / by); times p_d = d/dlog p_d
    ix, iy = 1.0 / bx, 1.0 / by
    dlog_p0 = bias2 * (2.0 * inv_sqrt_d - u * np.add.outer(ix, iy))
    if not per_axis:  # the two axes summed in closed form
        dlog_pl = 2.0 * cross * inv_sqrt_d - u * np.add.outer(qx * ix, qy * iy)
        grads = [K, 2.0 * dk_du * dlog_p0, -2.0 * dk_du * dlog_pl]
    else:
        grads = [K, 2.0 * dk_du * dlog_p0]
        for d in range(Xs.shape[1]):
            du = 2.0 * np.outer(Xs[:, d], Ys[:, d]) * inv_sqrt_d - u * np.add.outer(
                Xs[:, d] ** 2 * ix, Ys[:, d] ** 2 * iy
            )
            grads.append(-2.0 * dk_du * du)
    return K, np.stack(grads, axis=-1)
