"""The neural-network kernel's Gram matrix, its gradient and its expected Gram over quadrature
nodes, as compiled loops: the hot paths of prediction, of the tiles' GPs on spread inputs and of
the hyperparameter fit.

``K[i, j] = scale * asin(clip((bias2 + a_i . b_j) * ra_i * rb_j, -1, 1))``, with ``a [N, d]``,
``b [M, d]`` (d = 2 or 3) the inputs already divided by the length scales and ``ra``, ``rb`` the
per-input normalisers. numpy's ``arcsin`` calls the C library once per entry (~20 ns here); with
the optional ``numba`` (``pip install 'gpom[fast]'``) each entry is one pass of a compiled,
vectorised loop with a branch-free arcsine (the FreeBSD msun / musl rational approximation,
within 2.3e-16 of the C library's): a 300 x 900 Gram took 0.53 ms in numpy and 0.18 ms compiled
on a 2-core AMD EPYC machine (7.2 and 1.25 ms on an older one). Each inner loop counts from 0:
one that started at a row-dependent index (the triangle of a symmetric Gram) did not vectorise
and ran 2.7 times slower. The loops are compiled on first use (~2.5 s) and cached beside this
module (or in ``NUMBA_CACHE_DIR``); a cached load takes ~0.3 s a process. Without numba the
numpy code runs; tests hold the two to each other. The expected Gram
(:func:`arcsine_expected`) sums each pair of inputs' nodes as it evaluates them, with no array
of the kernel at every pair of nodes; without numba the quadrature's grouped sums
(:mod:`gpom.kernels.quadrature`) do it, and tests hold the two to each other too.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "COMPILED",
    "arcsine_expected",
    "arcsine_gram",
    "arcsine_gram_gradient",
    "arcsine_gram_numpy",
]


def arcsine_gram_numpy(
    a: np.ndarray,
    b: np.ndarray,
    bias2: float,
    ra: np.ndarray,
    rb: np.ndarray,
    scale: float,
    symmetric: bool = False,
) -> np.ndarray:
    """The Gram matrix in numpy, in place in one ``[N, M]`` array in column order (as the
    compiled one; ``symmetric`` is a hint)."""
    K = (b @ a.T).T
    K += bias2
    K *= ra[:, None]
    K *= rb[None, :]
    np.clip(K, -1.0, 1.0, out=K)
    np.arcsin(K, out=K)
    K *= scale
    return K


try:
    import numba
except ImportError:  # the optional extra is not installed: numpy does it
    numba = None

COMPILED = numba is not None

if COMPILED:
    # asin(x) = x + x R(x^2) for |x| <= 1/2, pi/2 - 2 asin(sqrt((1 - |x|) / 2)) above, with
    # R(z) = z P(z) / Q(z) (msun e_asin.c coefficients; its error is below 2^-58 on [0, 1/4])
    _P = (
        1.66666666666666657415e-01,
        -3.25565818622400915405e-01,
        2.01212532134862925881e-01,
        -4.00555345006794114027e-02,
        7.91534994289814532176e-04,
        3.47933107596021167570e-05,
    )
    _Q = (
        -2.40339491173441421878e00,
        2.02094576023350569471e00,
        -6.88283971605453293030e-01,
        7.70381505559019352791e-02,
    )
    # no reassociation: only what lets the loop vectorise (finite inputs, fused multiply-add)
    _FLAGS = {"nnan", "ninf", "nsz", "contract"}

    @numba.njit(fastmath=_FLAGS, error_model="numpy", inline="always", cache=True)
    def _asin(x: float) -> float:  # pragma: no cover - compiled
        a = abs(x)
        big = a > 0.5
        z = 0.5 - 0.5 * a if big else a * a
        s = np.sqrt(z) if big else a
        p = z * (_P[0] + z * (_P[1] + z * (_P[2] + z * (_P[3] + z * (_P[4] + z * _P[5])))))
        q = 1.0 + z * (_Q[0] + z * (_Q[1] + z * (_Q[2] + z * _Q[3])))
        r = s + s * (p / q)
        r = 0.5 * np.pi - 2.0 * r if big else r
        return r if x >= 0.0 else -r

    @numba.njit(fastmath=_FLAGS, error_model="numpy", cache=True, nogil=True)
    def _gram_t(a0, a1, b, bias2, ra, rb, scale, symmetric):  # pragma: no cover - compiled
        """The transpose ``[M, N]``, one row per point of ``b``: stored, it is ``K`` in column
        order, which the triangular solve of the variance takes without a copy."""
        n, m = a0.shape[0], b.shape[0]
        Kt = np.empty((m, n))
        for j in range(m):
            b0, b1, r = b[j, 0], b[j, 1], rb[j]
            row = Kt[j]
            start = j if symmetric else 0
            for t in range(n - start):  # from 0: a loop from `start` did not vectorise
                i = start + t
                u = (bias2 + a0[i] * b0 + a1[i] * b1) * (ra[i] * r)
                row[i] = scale * _asin(min(1.0, max(-1.0, u)))
        if symmetric:  # the rest mirrors what was evaluated
            for j in range(m):
                for i in range(j):
                    Kt[j, i] = Kt[i, j]
        return Kt

    @numba.njit(fastmath=_FLAGS, error_model="numpy", cache=True, nogil=True)
    def _gram_t3(a0, a1, a2, b, bias2, ra, rb, scale, symmetric):  # pragma: no cover - compiled
        """:func:`_gram_t` of 3-D inputs."""
        n, m = a0.shape[0], b.shape[0]
        Kt = np.empty((m, n))
        for j in range(m):
            b0, b1, b2, r = b[j, 0], b[j, 1], b[j, 2], rb[j]
            row = Kt[j]
            start = j if symmetric else 0
            for t in range(n - start):
                i = start + t
                u = (bias2 + a0[i] * b0 + a1[i] * b1 + a2[i] * b2) * (ra[i] * r)
                row[i] = scale * _asin(min(1.0, max(-1.0, u)))
        if symmetric:
            for j in range(m):
                for i in range(j):
                    Kt[j, i] = Kt[i, j]
        return Kt

    @numba.njit(fastmath=_FLAGS, error_model="numpy", cache=True, nogil=True)
    def _gradient(a, b, bias2, variance, per_axis, symmetric):  # pragma: no cover - compiled
        """``K [N, M]`` and ``dK/dlog(variance, bias, lengthscale[s])`` as ``[P, N, M]``."""
        n, m = a.shape[0], b.shape[0]
        c = variance * 2.0 / np.pi
        G = np.empty((4 if per_axis else 3, n, m))
        qa = a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1]
        qb = b[:, 0] * b[:, 0] + b[:, 1] * b[:, 1]
        ia = 1.0 / (1.0 + 2.0 * (bias2 + qa))
        ib = 1.0 / (1.0 + 2.0 * (bias2 + qb))
        sa, sb = np.sqrt(ia), np.sqrt(ib)
        for i in range(n):
            a0, a1 = a[i, 0], a[i, 1]
            start = i if symmetric else 0
            for t in range(m - start):
                j = start + t
                cross = a0 * b[j, 0] + a1 * b[j, 1]
                isd = sa[i] * sb[j]  # 1 / sqrt((1 + 2 xt P xt)(1 + 2 yt P yt))
                u = min(1.0, max(-1.0, 2.0 * (bias2 + cross) * isd))
                k = c * _asin(u)
                dk = c / np.sqrt(max(1.0 - u * u, 1e-300))
                mix = ia[i] + ib[j]
                G[0, i, j] = k
                G[1, i, j] = 2.0 * dk * bias2 * (2.0 * isd - u * mix)
                if per_axis:
                    for d in range(2):
                        ad, bd = a[i, d], b[j, d]
                        du = 2.0 * ad * bd * isd - u * (ad * ad * ia[i] + bd * bd * ib[j])
                        G[2 + d, i, j] = -2.0 * dk * du
                else:
                    du = 2.0 * cross * isd - u * (qa[i] * ia[i] + qb[j] * ib[j])
                    G[2, i, j] = -2.0 * dk * du
        if symmetric:
            for p in range(G.shape[0]):
                for i in range(n):
                    for j in range(i):
                        G[p, i, j] = G[p, j, i]
        return G

    @numba.njit(fastmath=_FLAGS, error_model="numpy", cache=True, nogil=True)
    def _expected_t(a, wa, offa, b, wb, offb, bias2, ra, rb, scale, symmetric):  # pragma: no cover
        """The expected Gram's transpose ``[Nb, Na]`` from the nodes of each input, summed as
        they are evaluated (no ``[Ta, Tb]`` array of the kernel at every pair of nodes).

        ``a [d, Ta]`` (d = 2 or 3, one row per coordinate), ``b [Tb, d]``: the nodes of the
        inputs in a row, input ``i``'s from ``offa[i]`` to ``offa[i + 1]``; ``wa``, ``wb``
        their weights (each input's summing to one); ``ra``, ``rb`` the nodes' normalisers.
        ``symmetric`` (``b`` is ``a``): the pairs ``i < j`` are evaluated, once each, and
        mirrored; the diagonal is left 0 (the caller's single expectation goes there).
        """
        dim, n, m = a.shape[0], offa.shape[0] - 1, offb.shape[0] - 1
        Kt = np.zeros((m, n))
        acc = np.empty(a.shape[1])
        a0, a1 = a[0], a[1]
        a2 = a[2] if dim == 3 else a[1]
        single = offa[n] == n
        for j in range(m):
            i_end = j if symmetric else n  # inputs of a paired with input j
            end = offa[i_end]
            if end == 0:
                continue
            acc[:end] = 0.0
            for s in range(offb[j], offb[j + 1]):
                b0, b1, w, r = b[s, 0], b[s, 1], wb[s], rb[s]
                if dim == 3:
                    b2 = b[s, 2]
                    for k in range(end):
                        u = (bias2 + a0[k] * b0 + a1[k] * b1 + a2[k] * b2) * (ra[k] * r)
                        acc[k] += w * _asin(min(1.0, max(-1.0, u)))
                else:
                    for k in range(end):
                        u = (bias2 + a0[k] * b0 + a1[k] * b1) * (ra[k] * r)
                        acc[k] += w * _asin(min(1.0, max(-1.0, u)))
            row = Kt[j]
            if single:  # every input of a one node: a loop that vectorises
                for i in range(i_end):
                    row[i] = scale * (wa[i] * acc[i])
                continue
            for i in range(i_end):
                lo, count = offa[i], offa[i + 1] - offa[i]
                if count == 1:  # the same bits as the loop below
                    row[i] = scale * (wa[lo] * acc[lo])
                    continue
                t = 0.0
                for c in range(count):
                    t += wa[lo + c] * acc[lo + c]
                row[i] = scale * t
        if symmetric:
            for j in range(m):
                for i in range(j):
                    Kt[i, j] = Kt[j, i]
        return Kt


def arcsine_expected(
    a: np.ndarray,
    wa: np.ndarray,
    offa: np.ndarray,
    b: np.ndarray,
    wb: np.ndarray,
    offb: np.ndarray,
    bias2: float,
    ra: np.ndarray,
    rb: np.ndarray,
    scale: float,
    symmetric: bool = False,
) -> np.ndarray:
    """Compiled: the expected Gram ``[Na, Nb]`` (in column order) of inputs given by their
    quadrature nodes: ``K[i, j] = sum_r sum_s wa_r wb_s k(a_r, b_s)`` over input ``i``'s nodes
    ``r`` (rows ``offa[i]:offa[i + 1]`` of ``a [Ta, d]``) and input ``j``'s ``s``, nodes
    already divided by the length scales, ``ra``, ``rb`` their normalisers (as
    :func:`arcsine_gram`'s). ``symmetric``: ``b`` is ``a`` (``ra`` a multiple of ``rb``); each
    pair is evaluated once and the diagonal left 0. Without numba, or inputs not 2-D or 3-D:
    None (the quadrature's own sums, :mod:`gpom.kernels.quadrature`, then do it)."""
    if not COMPILED or a.shape[1] not in (2, 3):
        return None
    return _expected_t(
        np.ascontiguousarray(np.asarray(a, dtype=float).T),
        np.ascontiguousarray(wa, dtype=float),
        np.ascontiguousarray(offa, dtype=np.int64),
        np.ascontiguousarray(b, dtype=float),
        np.ascontiguousarray(wb, dtype=float),
        np.ascontiguousarray(offb, dtype=np.int64),
        float(bias2),
        np.ascontiguousarray(ra, dtype=float),
        np.ascontiguousarray(rb, dtype=float),
        float(scale),
        bool(symmetric),
    ).T


def arcsine_gram_gradient(
    a: np.ndarray, b: np.ndarray, bias2: float, variance: float, per_axis: bool, symmetric: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Compiled: the neural-network kernel ``K [N, M]`` and its gradient ``[N, M, P]`` w.r.t.
    the logs of (variance, bias, lengthscale or one per axis), for inputs ``a``, ``b`` already
    divided by the length scales (the numpy twin is in :mod:`gpom.kernels.neural_network`)."""
    G = _gradient(
        np.ascontiguousarray(a, dtype=float),
        np.ascontiguousarray(b, dtype=float),
        float(bias2),
        float(variance),
        bool(per_axis),
        bool(symmetric),
    )
    return G[0], np.moveaxis(G, 0, -1)


def arcsine_gram(
    a: np.ndarray,
    b: np.ndarray,
    bias2: float,
    ra: np.ndarray,
    rb: np.ndarray,
    scale: float,
    symmetric: bool = False,
) -> np.ndarray:
    """The Gram matrix ``[N, M]``, in column order (see the module notes). ``symmetric``: the
    matrix is (``b`` is ``a`` and ``ra`` a multiple of ``rb``): one triangle is evaluated and
    mirrored."""
    a = np.asarray(a, dtype=float)
    if not COMPILED or a.shape[1] not in (2, 3):
        return arcsine_gram_numpy(a, b, bias2, ra, rb, scale, symmetric)
    if a.shape[1] == 3:
        return _gram_t3(
            *(np.ascontiguousarray(a[:, k]) for k in range(3)),
            np.ascontiguousarray(b, dtype=float),
            float(bias2),
            np.ascontiguousarray(ra, dtype=float),
            np.ascontiguousarray(rb, dtype=float),
            float(scale),
            bool(symmetric),
        ).T
    return _gram_t(
        np.ascontiguousarray(a[:, 0]),
        np.ascontiguousarray(a[:, 1]),
        np.ascontiguousarray(b, dtype=float),
        float(bias2),
        np.ascontiguousarray(ra, dtype=float),
        np.ascontiguousarray(rb, dtype=float),
        float(scale),
        bool(symmetric),
    ).T
