"""Gauss-Hermite quadrature of kernel expectations over Gaussian inputs (paper step 5).

For ``x ~ N(mu, S)`` in d dimensions (2 or 3), ``E[g(x)] ~= sum_q w_q g(mu + V D xi_q)`` with
``S = V D^2 V^T`` (principal axes ``V``, their standard deviations ``D``) and the tensor product
of probabilists' Hermite nodes ``xi_q``, ``n_k`` of them along axis ``k``, weights normalised to
sum to one. The expected kernel between two independent Gaussian inputs is the double sum over
both node sets.

How many nodes an axis needs depends on its spread against the kernel's length scale,
``rho = (standard deviation along the axis) / kernel.quadrature_scale()``: the neural-network
kernel has a kink where its two inputs meet, so the rule's error falls slowly with the node
count once two spread inputs overlap. :data:`SPREAD_LIMITS` lists, for each count of nodes per
axis, the largest ``rho`` it serves with an error below 1% of the kernel's variance (measured
against a 30-point rule over several length scales and biases, and in 3-D against Monte Carlo,
``docs/quadrature.md``); an axis with ``rho`` at most :data:`POINT_SPREAD` takes one node (its
mean), and an input whose every axis does is a point. Giving each axis its own count keeps a
3-D input cheap where it is thin: a ground robot's points spread in the plane and barely in
height, 2 x 2 x 1 nodes instead of 2^3. SLAM-corrected poses give points almost everywhere;
dead-reckoned ones need up to 8 nodes along their widest axes.

A kernel that sums nodes itself (the NN kernel with numba: ``fuses_nodes``) gets each input's
nodes in input order (:meth:`GaussHermite.node_set`, kept by a GP for its fit and predictions)
and computes the whole expected Gram in one compiled loop. Otherwise (and for gradients) inputs
are grouped by their counts: within a group every input has the same nodes' layout, so the
expected Gram block between two groups is a reshape and two weighted sums of the kernel at
the nodes, ``[n_a, q_a] x [n_b, q_b]``, evaluated in row blocks to bound memory.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
from numpy.polynomial.hermite_e import hermegauss

from gpom.kernels._nodes import build_nodes, build_nodes_2

__all__ = ["POINT_SPREAD", "SPREAD_LIMITS", "GaussHermite", "NodeGroup", "NodeSet", "spread"]


class Kernel(Protocol):
    """What the quadrature needs of a covariance function (:class:`gpom.kernels.base.Kernel`
    has it; this module sits below it): values and gradients at point inputs, its diagonal, its
    log hyperparameters ``theta`` and the length its nodes are chosen against."""

    theta: np.ndarray

    def __call__(
        self, X: np.ndarray, Y: np.ndarray | None = None, eval_gradient: bool = False
    ) -> Any: ...

    def diag(self, X: np.ndarray, eval_gradient: bool = False) -> Any: ...

    def quadrature_scale(self) -> float | None: ...

    def node_expectation(self, A: Any, B: Any, symmetric: bool) -> np.ndarray | None: ...

    @property
    def fuses_nodes(self) -> bool: ...


#: Let a kernel that sums its nodes itself (:meth:`Kernel.node_expectation`: the NN kernel's
#: compiled loop) compute the expected Gram without gradients; False: the grouped sums of
#: :func:`_block` for every kernel (the reference that loop is tested against).
FUSED = True

_BLOCK = 2_000_000  # kernel entries (times gradient components) evaluated at once

#: Nodes per axis -> the largest spread ``rho`` (input std / kernel length scale) for which the
#: rule's error stays below 1% of the kernel's variance (``docs/quadrature.md``).
SPREAD_LIMITS: dict[int, float] = {2: 0.1, 4: 0.2, 6: 0.3, 8: 0.4}

#: Axes with a spread ``rho`` at most this take one node, their mean (error at most 0.21% of the
#: kernel's variance, ``docs/quadrature.md``); an input whose every axis does is a point.
POINT_SPREAD = 0.01


def spread(S: np.ndarray) -> np.ndarray:
    """Standard deviation ``[N]`` of each covariance ``S [N, d, d]`` along its widest axis."""
    if S.shape[-1] == 3:
        return np.sqrt(np.clip(_largest_eigenvalue_3(S), 0.0, None))
    if S.shape[-1] != 2:
        return np.sqrt(np.clip(np.linalg.eigvalsh(S)[..., -1], 0.0, None))
    tr, det = S[:, 0, 0] + S[:, 1, 1], S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] ** 2
    return np.sqrt(np.clip(0.5 * tr + np.sqrt(np.clip(0.25 * tr**2 - det, 0.0, None)), 0.0, None))


def _largest_eigenvalue_3(S: np.ndarray) -> np.ndarray:
    """The largest eigenvalue ``[N]`` of symmetric ``S [N, 3, 3]`` in closed form (Smith 1961:
    the characteristic cubic solved by its trigonometric roots), without a LAPACK call a
    matrix."""
    a, b, c = S[:, 0, 0], S[:, 1, 1], S[:, 2, 2]
    off = S[:, 0, 1] ** 2 + S[:, 0, 2] ** 2 + S[:, 1, 2] ** 2
    q = (a + b + c) / 3.0
    p = np.sqrt(((a - q) ** 2 + (b - q) ** 2 + (c - q) ** 2 + 2.0 * off) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    # det((S - q I) / p) / 2, the cosine of three times the largest root's angle
    u, v, w = (a - q) / safe, (b - q) / safe, (c - q) / safe
    xy, xz, yz = S[:, 0, 1] / safe, S[:, 0, 2] / safe, S[:, 1, 2] / safe
    det = u * (v * w - yz * yz) - xy * (xy * w - yz * xz) + xz * (xy * yz - v * xz)
    phi = np.arccos(np.clip(0.5 * det, -1.0, 1.0)) / 3.0
    return np.where(p > 0, q + 2.0 * p * np.cos(phi), q)


def principal_axes(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviations ``[N, d]`` along the principal axes of ``S [N, d, d]`` (ascending)
    and the axes as columns ``[N, d, d]`` (2-D: :func:`_axes_2`)."""
    if S.shape[-1] == 2:
        return _axes_2(S)
    lam, V = np.linalg.eigh(S) if len(S) else (np.zeros(S.shape[:-1]), np.zeros(S.shape))
    return np.sqrt(np.clip(lam, 0.0, None)), V


def _axes_2(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`principal_axes` of 2 x 2 covariances in closed form, without a LAPACK call a
    matrix: the larger eigenvalue from the trace and determinant, the smaller as the determinant
    over it (no cancellation for thin inputs), the major axis at ``atan2(2 b, a - c) / 2``. An
    axis's sign may differ from LAPACK's; the Hermite nodes are symmetric, so the nodes are the
    same."""
    a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
    half = 0.5 * (a - c)
    top = 0.5 * (a + c) + np.hypot(half, b)
    det = np.clip(a * c - b * b, 0.0, None)
    low = np.divide(det, top, out=np.zeros_like(top), where=top > 0)
    sd = np.sqrt(np.clip(np.column_stack([np.minimum(low, top), top]), 0.0, None))
    angle = 0.5 * np.arctan2(b, half)  # atan2(2b, a - c) / 2
    cos, sin = np.cos(angle), np.sin(angle)
    V = np.empty(S.shape)
    V[:, 0, 0], V[:, 1, 0] = -sin, cos  # the minor axis
    V[:, 0, 1], V[:, 1, 1] = cos, sin  # the major axis
    return sd, V


@functools.lru_cache(maxsize=64)
def product_rule(counts: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The tensor product of ``counts[k]`` probabilists' Hermite nodes on axis ``k`` (one node:
    the axis's mean), weights summing to one."""
    axes = [hermegauss(n) if n > 1 else (np.zeros(1), np.ones(1)) for n in counts]
    grids = np.meshgrid(*(xi for xi, _ in axes), indexing="ij")
    nodes = np.column_stack([g.ravel() for g in grids])
    weights = functools.reduce(np.multiply.outer, [w / w.sum() for _, w in axes]).ravel()
    nodes.flags.writeable = weights.flags.writeable = False  # shared: read only
    return nodes, weights


@dataclass(frozen=True)
class NodeGroup:
    """Inputs ``index [n]`` of a set that share one rule of ``q`` nodes: ``X [n * q, d]``
    (each input's nodes in a row), weights ``w [q]``."""

    index: np.ndarray
    X: np.ndarray
    w: np.ndarray

    @property
    def n(self) -> int:
        return len(self.index)

    @property
    def q(self) -> int:
        return len(self.w)


@dataclass(frozen=True)
class NodeSet:
    """The quadrature nodes of ``N`` inputs in input order: input ``i``'s are the rows
    ``offsets[i]:offsets[i + 1]`` of ``X [T, d]``, with weights ``w [T]`` (each input's summing
    to one). What a kernel that sums its nodes itself takes
    (:meth:`~gpom.kernels.base.Kernel.node_expectation`)."""

    X: np.ndarray
    w: np.ndarray
    offsets: np.ndarray

    @property
    def n(self) -> int:
        return len(self.offsets) - 1


def _node_set(groups: list[NodeGroup], n: int) -> NodeSet:
    """The groups' nodes gathered in input order."""
    q = np.zeros(n, dtype=np.int64)
    for g in groups:
        q[g.index] = g.q
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(q, out=offsets[1:])
    X = np.empty((int(offsets[-1]), groups[0].X.shape[1]))
    w = np.empty(len(X))
    for g in groups:
        rows = (offsets[g.index][:, None] + np.arange(g.q)).ravel()
        X[rows] = g.X
        w[rows] = np.tile(g.w, g.n)
    return NodeSet(X, w, offsets)


@dataclass(frozen=True)
class GaussHermite:
    """Tensor-product Gauss-Hermite rule along each input's principal axes, the node count of
    each axis chosen from its spread against the kernel's length scale (:data:`SPREAD_LIMITS`).

    ``n_points``: the fewest nodes along an axis that is not a point; ``max_points``: the
    most (spreads beyond the last limit get these, with errors above 1%). ``scale``: the length
    the spreads are measured against; None: the kernel's own
    :meth:`~gpom.kernels.base.Kernel.quadrature_scale` at each call. A hyperparameter fit holds
    it fixed (:meth:`for_kernel` of the starting kernel), so the node counts, and with them the
    objective, do not jump as the length scale moves. Kernels without a scale give every axis
    with a nonzero spread ``n_points`` nodes.
    """

    n_points: int = 2
    max_points: int = 8
    scale: float | None = None

    def for_kernel(self, kernel: Kernel) -> GaussHermite:
        """This rule with its ``scale`` fixed at ``kernel``'s."""
        return replace(self, scale=kernel.quadrature_scale())

    def node_counts(self, S: np.ndarray, scale: float | None) -> np.ndarray:
        """Nodes ``[N, d]`` along each principal axis of covariances ``S [N, d, d]``, the axes in
        ascending order of spread."""
        sd, _ = principal_axes(np.asarray(S, dtype=float))
        return self._counts(sd, scale)

    def _counts(self, sd: np.ndarray, scale: float | None) -> np.ndarray:
        most = max(self.n_points, self.max_points)
        if scale is None:
            return np.where(sd > 0, self.n_points, 1)
        rho = sd / scale
        counts = np.full(sd.shape, most)
        for q, limit in sorted(SPREAD_LIMITS.items(), reverse=True):
            counts[rho <= limit] = q
        counts = np.clip(counts, self.n_points, most)
        counts[rho <= POINT_SPREAD] = 1
        return counts

    def _all_points(self, S: np.ndarray, scale: float | None) -> bool:
        """Whether every input is a point (its widest spread <= its trace's root): no axes, no
        sorting."""
        if not len(S) or scale is None:
            return False
        trace = S[:, 0, 0] + S[:, 1, 1]  # as np.trace sums the diagonal, without its overhead
        for k in range(2, S.shape[-1]):
            trace = trace + S[:, k, k]
        top = float(np.max(trace))
        return top <= (POINT_SPREAD * scale) ** 2 * (1.0 - 1e-9)

    def groups(self, mu: np.ndarray, S: np.ndarray, scale: float | None) -> list[NodeGroup]:
        """The quadrature nodes of Gaussians ``mu [N, d]``, ``S [N, d, d]``, grouped by their
        node counts per principal axis."""
        mu, S = np.asarray(mu, dtype=float), np.asarray(S, dtype=float)
        if self._all_points(S, scale):
            return [NodeGroup(np.arange(len(mu)), mu.copy(), np.ones(1))]
        sd, V = principal_axes(S)
        return _groups(mu, sd, V, self._counts(sd, scale))

    def _scale(self, kernel: Kernel) -> float | None:
        """The length the inputs' spreads are measured against: the rule's, else the kernel's."""
        return kernel.quadrature_scale() if self.scale is None else self.scale

    def node_set(self, mu: np.ndarray, S: np.ndarray, scale: float | None) -> NodeSet:
        """The quadrature nodes of Gaussians ``mu [N, d]``, ``S [N, d, d]`` in input order (as
        :meth:`groups` makes them, gathered by one compiled loop where numba is installed). A
        GP computes them once for its fit and its predictions (:class:`gpom.core.gp.LocalGP`)."""
        mu, S = np.asarray(mu, dtype=float), np.asarray(S, dtype=float)
        n = len(mu)
        if self._all_points(S, scale):
            return NodeSet(mu, np.ones(n), np.arange(n + 1))
        most = max(self.n_points, self.max_points)
        if mu.shape[1] == 2:  # axes, counts and nodes in one compiled loop
            built = build_nodes_2(mu, S, scale, SPREAD_LIMITS, self.n_points, most, POINT_SPREAD)
            if built is not None:
                return NodeSet(*built)
        sd, V = principal_axes(S)
        counts = self._counts(sd, scale)
        offsets = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.prod(counts, axis=1), out=offsets[1:])
        built = build_nodes(mu, sd, V, counts, offsets)
        if built is None:
            return _node_set(_groups(mu, sd, V, counts), n)
        return NodeSet(built[0], built[1], offsets)

    def expectation(
        self,
        kernel: Kernel,
        mu1: np.ndarray,
        S1: np.ndarray,
        mu2: np.ndarray | None = None,
        S2: np.ndarray | None = None,
        *,
        eval_gradient: bool = False,
        nodes: NodeSet | None = None,
    ):
        """See :meth:`gpom.kernels.base.Kernel.expected`; ``nodes``: the first set's, from
        :meth:`node_set` with this rule and scale (used where the kernel sums nodes itself)."""
        symmetric = mu2 is None
        if not eval_gradient and FUSED and getattr(kernel, "fuses_nodes", False):
            A = self.node_set(mu1, S1, self._scale(kernel)) if nodes is None else nodes
            if symmetric:
                B = A
            elif S2 is None:  # deterministic points: one node each
                mu2 = np.asarray(mu2, dtype=float)
                B = NodeSet(mu2, np.ones(len(mu2)), np.arange(len(mu2) + 1))
            else:
                B = self.node_set(mu2, S2, self._scale(kernel))
            K = _fused(kernel, A, B, symmetric)
            if K is not None:
                return K
        scale = self._scale(kernel)
        a = self.groups(mu1, S1, scale)
        n_a = len(mu1)
        if mu2 is None:
            b, n_b = a, n_a
        else:
            mu2 = np.asarray(mu2, dtype=float)
            n_b = len(mu2)
            if S2 is None:  # deterministic points: one node each
                b = [NodeGroup(np.arange(n_b), mu2, np.ones(1))]
            else:
                b = self.groups(mu2, S2, scale)
        n_par = len(kernel.theta) if eval_gradient else 0
        if len(a) == 1 and len(b) == 1 and a[0].q == 1 and b[0].q == 1:
            return _points(kernel, a[0], None if mu2 is None else b[0], eval_gradient)
        K = np.zeros((n_a, n_b))
        dK = np.zeros((n_a, n_b, n_par)) if eval_gradient else None
        for i, ga in enumerate(a):
            for j, gb in enumerate(b):
                if symmetric and j < i:
                    continue  # the mirror of a block already done
                Kb, dKb = _block(kernel, ga, gb, symmetric and i == j, n_par)
                rows, cols = np.ix_(ga.index, gb.index)
                K[rows, cols] = Kb
                if eval_gradient:
                    dK[rows, cols] = dKb
                if symmetric and j > i:
                    K[cols.T, rows.T] = Kb.T
                    if eval_gradient:
                        dK[cols.T, rows.T] = dKb.transpose(1, 0, 2)
        if symmetric:
            # The diagonal is the single expectation E[k(x_i, x_i)] of one variable
            # (``docs/quadrature.md``).
            for g in a:
                d = group_diagonal(kernel, g, eval_gradient)
                if eval_gradient:
                    K[g.index, g.index], dK[g.index, g.index, :] = d
                else:
                    K[g.index, g.index] = d
        return (K, dK) if eval_gradient else K


def _groups(mu: np.ndarray, sd: np.ndarray, V: np.ndarray, counts: np.ndarray) -> list[NodeGroup]:
    """The nodes of inputs ``mu [N, d]`` along axes ``V`` scaled by ``sd``, grouped by their
    ``counts [N, d]``."""
    # one integer a combination of counts (each below `base`), the groups in its order
    base = int(counts.max(initial=1)) + 1
    code = counts @ base ** np.arange(counts.shape[1] - 1, -1, -1)
    order = np.argsort(code, kind="stable")
    starts = np.flatnonzero(np.diff(code[order])) + 1
    out = []
    for index in np.split(order, starts) if len(order) else []:
        key = counts[index[0]]
        if np.all(key == 1):
            out.append(NodeGroup(index, mu[index], np.ones(1)))
            continue
        xi, w = product_rule(tuple(int(c) for c in key))
        L = V[index] * sd[index][:, None, :]  # [K, d, d]: the axes scaled by their spreads
        X = mu[index][:, None, :] + np.einsum("kij,qj->kqi", L, xi)  # [K, Q, d]
        out.append(NodeGroup(index, X.reshape(-1, mu.shape[1]), w))
    return out


def _fused(kernel: Kernel, A: NodeSet, B: NodeSet, symmetric: bool) -> np.ndarray | None:
    """The expected Gram from the kernel's own sums over the nodes (``B`` is ``A`` when
    ``symmetric``: the single expectation on the diagonal); points alone: the plain kernel.
    None where the kernel cannot (the grouped sums then do it)."""
    if len(A.X) == A.n and len(B.X) == B.n:  # every input a point
        K = kernel(A.X, None if symmetric else B.X)
    else:
        K = kernel.node_expectation(A, B, symmetric)
        if K is None:
            return None
    if symmetric:
        idx = np.arange(A.n)
        if len(A.X) == A.n:  # points: one node of weight 1 each
            K[idx, idx] = kernel.diag(A.X)
        else:
            K[idx, idx] = np.add.reduceat(A.w * kernel.diag(A.X), A.offsets[:-1]) if A.n else 0.0
    return K


def _points(kernel: Kernel, a: NodeGroup, b: NodeGroup | None, eval_gradient: bool):
    """Every input a point (one group of one node each; ``b`` None: ``a`` with itself): the
    plain kernel, its diagonal as the general path writes it (:func:`group_diagonal`), without the
    grouping's copies."""
    out = kernel(a.X, None if b is None else b.X, eval_gradient=eval_gradient)
    if b is not None:
        return out
    K, dK = out if eval_gradient else (out, None)
    idx = np.arange(a.n)
    if eval_gradient:
        K[idx, idx], dK[idx, idx, :] = group_diagonal(kernel, a, True)
        return K, dK
    K[idx, idx] = group_diagonal(kernel, a, False)
    return K


def _block(kernel: Kernel, a: NodeGroup, b: NodeGroup, symmetric: bool, n_par: int):
    """``E[k(x_i, x_j)]`` ``[n_a, n_b]`` (and its gradient ``[n_a, n_b, P]``) between two
    groups; ``symmetric`` when ``a`` is ``b`` (the blocks below the diagonal mirrored)."""
    qa, qb = a.q, b.q
    if qa == 1 and qb == 1:  # points: the plain kernel
        out = kernel(a.X, b.X, eval_gradient=n_par > 0)
        return out if n_par else (out, None)
    K = np.zeros((a.n, b.n))
    dK = np.zeros((a.n, b.n, n_par)) if n_par else None
    step = max(1, _BLOCK // (len(b.X) * (1 + n_par) * qa))  # inputs of a per block
    for i0 in range(0, a.n, step):
        i1 = min(i0 + step, a.n)
        j0 = i0 if symmetric else 0
        out = kernel(a.X[i0 * qa : i1 * qa], b.X[j0 * qb :], eval_gradient=n_par > 0)
        parts = [out[0] if n_par else out]
        parts += [out[1][..., p] for p in range(n_par)]
        targets = [K] + [dK[..., p] for p in range(n_par)]
        for target, k in zip(targets, parts, strict=True):
            if k.flags.f_contiguous:  # the compiled kernel's column order: no copy
                kt = k.T.reshape(-1, qb, i1 - i0, qa) @ a.w  # [B, qb, A]
                block = np.einsum("bra,r->ab", kt, b.w)
            else:
                kk = np.ascontiguousarray(k).reshape(i1 - i0, qa, -1, qb) @ b.w  # [A, qa, B]
                block = np.einsum("aqb,q->ab", kk, a.w)
            target[i0:i1, j0:] += block
            if symmetric:  # the block's own square counts once; mirror the rest
                target[i1:, i0:i1] += block[:, i1 - i0 :].T
    return K, dK


def group_diagonal(kernel: Kernel, g: NodeGroup, eval_gradient: bool):
    """``E[k(x_i, x_i)]`` ``[n]`` of each input of a group, from its own nodes."""
    if not eval_gradient:
        return kernel.diag(g.X).reshape(g.n, g.q) @ g.w
    d, dd = kernel.diag(g.X, eval_gradient=True)
    out = d.reshape(g.n, g.q) @ g.w
    grads = np.einsum("nqp,q->np", dd.reshape(g.n, g.q, -1), g.w)
    return out, grads
