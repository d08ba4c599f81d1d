"""Quadrature nodes of many Gaussian inputs as one compiled loop (optional ``numba``, as in
:mod:`gpom.kernels._arcsine`): each input's tensor product of Hermite nodes along its principal
axes, in input order. :func:`gpom.kernels.quadrature.GaussHermite.node_set` calls it; without
numba it gathers its groups' nodes in numpy (tests hold the two to each other).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.polynomial.hermite_e import hermegauss

from gpom.kernels._arcsine import COMPILED, numba

__all__ = ["COMPILED", "build_nodes", "build_nodes_2", "rule_tables"]


@functools.lru_cache(maxsize=8)
def rule_tables(most: int) -> tuple[np.ndarray, np.ndarray]:
    """Probabilists' Hermite nodes and weights (summing to one) of 1 to ``most`` nodes: row
    ``c`` of ``[most + 1, most]`` holds the rule of ``c`` nodes (one node: 0, weight 1)."""
    xi, wi = np.zeros((most + 1, most)), np.zeros((most + 1, most))
    wi[1, 0] = 1.0
    for c in range(2, most + 1):
        x, w = hermegauss(c)
        xi[c, :c], wi[c, :c] = x, w / w.sum()
    xi.flags.writeable = wi.flags.writeable = False
    return xi, wi


if COMPILED:

    @numba.njit(cache=True, nogil=True)
    def _build(mu, sd, V, counts, offsets, xi, wi):  # pragma: no cover - compiled
        """Nodes ``[T, d]`` and weights ``[T]`` of inputs ``mu [N, d]`` along the axes ``V``
        scaled by ``sd``, ``counts [N, d]`` nodes per axis, input ``i``'s from ``offsets[i]``;
        the first axis's index varies slowest (the order of ``quadrature.product_rule``)."""
        n, d = mu.shape
        X = np.empty((offsets[n], d))
        w = np.empty(offsets[n])
        for i in range(n):
            o = offsets[i]
            c0, c1 = counts[i, 0], counts[i, 1]
            c2 = counts[i, 2] if d == 3 else 1
            for p in range(c0):
                z0, w0 = xi[c0, p] * sd[i, 0], wi[c0, p]
                for q in range(c1):
                    z1, w1 = xi[c1, q] * sd[i, 1], w0 * wi[c1, q]
                    for r in range(c2):
                        if d == 3:
                            z2 = xi[c2, r] * sd[i, 2]
                            for k in range(3):
                                off = V[i, k, 0] * z0 + V[i, k, 1] * z1 + V[i, k, 2] * z2
                                X[o, k] = mu[i, k] + off
                            w[o] = w1 * wi[c2, r]
                        else:
                            for k in range(2):
                                X[o, k] = mu[i, k] + (V[i, k, 0] * z0 + V[i, k, 1] * z1)
                            w[o] = w1
                        o += 1
        return X, w

    @numba.njit(cache=True, nogil=True)
    def _build_2(mu, S, scale, limits, most, fewest, point, xi, wi):  # pragma: no cover
        """:func:`_build` of 2-D inputs from their covariances ``S [N, 2, 2]``: the principal
        axes in closed form (``quadrature._axes_2``'s formulas) and each axis's count from its
        spread (``GaussHermite._counts``: ``limits [L, 2]`` rows of (count, largest ``rho``)
        in ascending order, ``scale`` <= 0 for none); returns the offsets too."""
        n = mu.shape[0]
        sd = np.empty((n, 2))
        V = np.empty((n, 2, 2))
        counts = np.empty((n, 2), dtype=np.int64)
        offsets = np.zeros(n + 1, dtype=np.int64)
        for i in range(n):
            a, b, c = S[i, 0, 0], S[i, 0, 1], S[i, 1, 1]
            half = 0.5 * (a - c)
            top = 0.5 * (a + c) + np.hypot(half, b)
            det = max(a * c - b * b, 0.0)
            low = det / top if top > 0 else 0.0
            sd[i, 0] = np.sqrt(max(min(low, top), 0.0))
            sd[i, 1] = np.sqrt(max(top, 0.0))
            angle = 0.5 * np.arctan2(b, half)
            cos, sin = np.cos(angle), np.sin(angle)
            V[i, 0, 0], V[i, 1, 0] = -sin, cos
            V[i, 0, 1], V[i, 1, 1] = cos, sin
            for k in range(2):
                if scale <= 0:
                    q = fewest if sd[i, k] > 0 else 1
                else:
                    rho = sd[i, k] / scale
                    q = most
                    for r in range(limits.shape[0]):
                        if rho <= limits[r, 1]:
                            q = int(limits[r, 0])
                            break
                    q = min(max(q, fewest), most)
                    if rho <= point:
                        q = 1
                counts[i, k] = q
            offsets[i + 1] = offsets[i] + counts[i, 0] * counts[i, 1]
        X, w = _build(mu, sd, V, counts, offsets, xi, wi)
        return X, w, offsets


def build_nodes_2(
    mu: np.ndarray,
    S: np.ndarray,
    scale: float | None,
    limits: dict[int, float],
    fewest: int,
    most: int,
    point: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Compiled: the nodes ``[T, 2]``, weights ``[T]`` and offsets ``[N + 1]`` of 2-D inputs
    ``mu [N, 2]``, ``S [N, 2, 2]`` from their covariances in one loop (axes, counts by
    ``limits``, the rule's ``SPREAD_LIMITS``, between ``fewest`` and ``most`` nodes, one at
    ``rho <= point``; ``scale`` None: ``fewest`` on every axis with a spread). None without
    numba."""
    if not COMPILED:
        return None
    table = np.array(sorted(limits.items()), dtype=float).reshape(-1, 2)
    xi, wi = rule_tables(max(2, int(most)))
    return _build_2(
        np.ascontiguousarray(mu, dtype=float),
        np.ascontiguousarray(S, dtype=float),
        -1.0 if scale is None else float(scale),
        table,
        int(most),
        int(fewest),
        float(point),
        xi,
        wi,
    )


def build_nodes(
    mu: np.ndarray, sd: np.ndarray, V: np.ndarray, counts: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Compiled: the nodes ``[T, d]`` and weights ``[T]`` of inputs ``mu [N, d]`` with axes
    ``V [N, d, d]`` (columns), standard deviations ``sd [N, d]`` along them and ``counts
    [N, d]`` nodes per axis, input ``i``'s rows from ``offsets[i]`` (``[N + 1]``). None without
    numba or for inputs not 2-D or 3-D."""
    if not COMPILED or mu.shape[1] not in (2, 3):
        return None
    xi, wi = rule_tables(max(2, int(counts.max(initial=1))))
    return _build(
        np.ascontiguousarray(mu, dtype=float),
        np.ascontiguousarray(sd, dtype=float),
        np.ascontiguousarray(V, dtype=float),
        np.ascontiguousarray(counts, dtype=np.int64),
        np.ascontiguousarray(offsets, dtype=np.int64),
        xi,
        wi,
    )
