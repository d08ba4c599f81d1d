"""Expected kernels of inputs whose errors are shared: points of one scan, scans of one chain.

The expected Gram of :meth:`gpom.kernels.base.Kernel.expected` takes every pair of inputs as
independent. Points of one scan share its pose error, and scans close in an odometry chain share
most of theirs. Here each input is

    x_i = mu_i + J_i e_{s_i} + eps_i,    eps_i ~ N(0, A_i),

with ``A_i`` its own covariance (range and bearing noise), ``J_i [d, p]`` the linear map from its
scan's pose error to its position, ``s_i`` its scan, and the pose errors jointly Gaussian,
``Cov(e_s, e_t) = P_st`` (:func:`chain_pose_covariance` for a dead-reckoned chain). An input's
marginal covariance is ``A_i + J_i P_ss J_i^T`` (:func:`marginal_covariance`), two inputs'
cross-covariance ``C_ij = J_i P_{s_i s_j} J_j^T``.

:func:`joint_expected_gram` gives ``E[k(x_i, x_j)]`` over this joint distribution:

- ``rule="conditional"`` (the default): for scans ``s <= t`` write ``e_t = F e_s + r`` with
  ``F = P_ts P_ss^+`` and ``r ~ N(0, R)``, ``R = P_tt - F P_st``, independent of ``e_s``. Given
  ``e_s`` the two inputs are independent, ``N(mu_i + J_i e_s, A_i)`` and
  ``N(mu_j + J_j F e_s, A_j + J_j R J_j^T)``: the kernel's own independent expectation (its
  quadrature, or its closed form), averaged over sigma points of ``e_s``. Exact but for those
  sigma points. The average is smooth in ``e_s`` (both inputs move together), so few serve: the
  unscented ``2p`` points by default.
- ``rule="difference"``: each pair as independent inputs with covariances
  ``Sigma_i - C`` and ``Sigma_j - C``, ``C`` the symmetric part of ``C_ij``: the covariance of
  ``x_i - x_j`` is kept, so a stationary kernel's expectation is exact (the squared-exponential's
  always takes it, in closed form), but each pair has its own covariances: no quadrature nodes
  are shared between pairs.

Test points are deterministic, so the test cross-covariance needs only each input's marginal:
``kernel.expected(mu, marginal_covariance(...), X)``.

Shapes: means ``[N, d]``, covariances ``[N, d, d]``, Jacobians ``[N, d, p]``, scans ``[N]``,
pose covariances ``[S, S, p, p]`` (joint) or ``[S, p, p]`` (scans independent: shared within a
scan only).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.polynomial.hermite_e import hermegauss

from gpom.errors import InputError
from gpom.kernels.base import Kernel
from gpom.kernels.neural_network import NeuralNetworkKernel
from gpom.kernels.quadrature import (
    GaussHermite,
    NodeSet,
    group_diagonal,
    principal_axes,
    product_rule,
)
from gpom.kernels.squared_exponential import SquaredExponentialKernel

__all__ = [
    "RULES",
    "SIGMA_POINTS",
    "chain_pose_covariance",
    "joint_expected_gram",
    "marginal_covariance",
    "pose_sigma_points",
]

#: The rules of :func:`joint_expected_gram`.
RULES = ("conditional", "difference", "independent")
#: How :func:`joint_expected_gram`'s conditional rule averages over a scan's pose error:
#: at its mean (1 point), the unscented ``2p`` points, or ``3^p`` Gauss-Hermite points.
SIGMA_POINTS = ("mean", "unscented", "gauss-hermite")

_PAIRS = 400_000  # kernel values of the difference rule evaluated at once


def pose_sigma_points(P: np.ndarray, kind: str = "unscented") -> tuple[np.ndarray, np.ndarray]:
    """Points ``[K, p]`` and weights ``[K]`` (summing to one) for expectations over
    ``e ~ N(0, P)``, ``P [p, p]`` (any PSD matrix).

    ``kind``: ``"mean"`` (the mean, exact for functions linear in ``e``), ``"unscented"``
    (``+-sqrt(p)`` standard deviations along each axis of ``P``'s root, weights ``1 / 2p``: exact
    to third order) or ``"gauss-hermite"`` (3 nodes an axis, ``3^p`` points: fifth order).
    """
    p = P.shape[-1]
    root = _psd_sqrt(P)
    if kind == "mean":
        return np.zeros((1, p)), np.ones(1)
    if kind == "unscented":
        xi = np.sqrt(p) * np.concatenate([np.eye(p), -np.eye(p)])
        return xi @ root.T, np.full(2 * p, 1.0 / (2 * p))
    if kind == "gauss-hermite":
        x, w = hermegauss(3)
        grids = np.meshgrid(*([x] * p), indexing="ij")
        xi = np.column_stack([g.ravel() for g in grids])
        weights = np.prod(np.meshgrid(*([w / w.sum()] * p), indexing="ij"), axis=0).ravel()
        return xi @ root.T, weights
    raise InputError(f"sigma points: one of {SIGMA_POINTS}, got {kind!r}")


def marginal_covariance(
    own_cov: np.ndarray, jacobian: np.ndarray, scan: np.ndarray, pose_cov: np.ndarray
) -> np.ndarray:
    """Each input's covariance ``A_i + J_i P_ss J_i^T`` ``[N, d, d]`` (what the independent
    expected kernel and the test cross-covariance take)."""
    P = _per_scan(np.asarray(pose_cov, dtype=float))
    J = np.asarray(jacobian, dtype=float)
    return np.asarray(own_cov, dtype=float) + J @ P[scan] @ J.swapaxes(-1, -2)


def chain_pose_covariance(transitions: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """The joint covariance ``[S, S, p, p]`` of the poses of a chain ``e_{k+1} = F_k e_k + u_k``
    (``u_k`` independent of the past): ``P_tt = covs[t]`` and ``P_ts = F_{t-1} ... F_s P_ss``
    for ``t > s``.

    Parameters
    ----------
    transitions : ``F_k [S - 1, p, p]``; for dead reckoning the Jacobians of each composition
        with respect to the pose before (:func:`gpom.poses.compose_jacobians`' first).
    covs : the marginal covariances ``[S, p, p]`` (:func:`gpom.poses.dead_reckoning`'s).
    """
    F, covs = np.asarray(transitions, dtype=float), np.asarray(covs, dtype=float)
    n, p = len(covs), covs.shape[-1]
    out = np.zeros((n, n, p, p))
    for s in range(n):
        block = covs[s]
        out[s, s] = block
        for t in range(s + 1, n):
            block = F[t - 1] @ block
            out[t, s], out[s, t] = block, block.T
    return out


def joint_expected_gram(
    kernel: Kernel,
    mean: np.ndarray,
    own_cov: np.ndarray,
    jacobian: np.ndarray,
    scan: np.ndarray,
    pose_cov: np.ndarray,
    *,
    rule: str = "conditional",
    sigma_points: str = "unscented",
    quadrature: GaussHermite | None = None,
) -> np.ndarray:
    """The expected Gram ``E[k(x_i, x_j)]`` ``[N, N]`` of inputs whose errors are shared.

    Parameters
    ----------
    kernel : the covariance function (:class:`NeuralNetworkKernel` or
        :class:`SquaredExponentialKernel`; others by the conditional rule).
    mean : input means ``mu_i [N, d]``.
    own_cov : each input's own (independent) covariance ``A_i [N, d, d]``.
    jacobian : ``J_i [N, d, p]``, the input's position as a linear map of its scan's pose error
        (:func:`gpom.core.uncertainty.beam_jacobians`).
    scan : the scan ``s_i`` of each input ``[N]``, integers in ``[0, S)``.
    pose_cov : the scans' pose covariances, joint ``[S, S, p, p]``
        (:func:`chain_pose_covariance`) or per scan ``[S, p, p]`` (scans independent).
    rule : ``"conditional"``, ``"difference"`` (module notes) or ``"independent"`` (every pair
        independent with its marginal covariance: the kernel's :meth:`~Kernel.expected`).
        The squared-exponential kernel takes its closed form over the difference of the
        inputs whatever the rule but ``"independent"``: it is exact.
    sigma_points : the conditional rule's points over a scan's pose error
        (:data:`SIGMA_POINTS`).
    quadrature : the rule for the kernel's expectations (default :class:`GaussHermite`); its
        node counts are chosen against the kernel's ``quadrature_scale()`` unless it fixes one.

    Returns
    -------
    K : ``[N, N]``, symmetric; the diagonal is the single expectation ``E[k(x_i, x_i)]`` over the
        input's marginal, as :meth:`Kernel.expected` gives it.
    """
    mean, own, J, scan, P = _checked(mean, own_cov, jacobian, scan, pose_cov)
    q = quadrature or GaussHermite()
    if q.scale is None:
        q = replace(q, scale=kernel.quadrature_scale())
    total = own + J @ _per_scan(P)[scan] @ J.swapaxes(-1, -2)
    if rule == "independent":
        return kernel.expected(mean, total, quadrature=q)
    if rule not in RULES:
        raise InputError(f"rule: one of {RULES}, got {rule!r}")
    if isinstance(kernel, SquaredExponentialKernel):
        K = _se_difference(kernel, mean, total, J, scan, P)
    elif rule == "difference":
        K = _difference(kernel, mean, total, J, scan, P, q)
    else:
        K = _conditional(kernel, mean, own, J, scan, P, q, sigma_points)
    idx = np.arange(len(mean))
    K[idx, idx] = _expected_diagonal(kernel, mean, total, q)
    return K


# -- the rules ------------------------------------------------------------------------------


def _conditional(kernel, mean, own, J, scan, P, q, kind) -> np.ndarray:
    """The conditional rule (module notes), block by block of scans ``s <= t``."""
    n = len(mean)
    K = np.zeros((n, n))
    scans = np.unique(scan)
    members = {s: np.flatnonzero(scan == s) for s in scans}
    joint = P.ndim == 4
    for a, s in enumerate(scans):
        rows = members[s]
        Pss = P[s, s] if joint else P[s]
        e, w = pose_sigma_points(Pss, kind)
        later = np.concatenate([members[t] for t in scans[a + 1 :]] or [np.zeros(0, int)])
        # the later inputs given e_s: shifted by J_j F e_s, their covariance grown by J_j R J_j^T
        if joint and later.size:
            pinv = np.linalg.pinv(Pss, rcond=1e-12, hermitian=True)
            F = np.einsum("nij,jk->nik", P[scan[later], s], pinv)  # F_ts per later input
            R = P[scan[later], scan[later]] - F @ P[s, scan[later]]
            R = _clip_psd(R)
            JF = J[later] @ F
            cov_later = own[later] + J[later] @ R @ J[later].swapaxes(-1, -2)
            correlated = np.any(np.abs(JF) > 0, axis=(1, 2))
        else:
            JF = np.zeros((later.size, *J.shape[1:]))
            cov_later = own[later] + J[later] @ _per_scan(P)[scan[later]] @ J[later].swapaxes(
                -1, -2
            )
            correlated = np.zeros(later.size, dtype=bool)
        tied = np.flatnonzero(correlated)
        base_rows = _nodes(kernel, mean[rows], own[rows], q)
        base_later = _nodes(kernel, mean[later[tied]], cov_later[tied], q)
        # uncorrelated later inputs: the independent expectation with both marginals, once
        free = later[~correlated]
        if free.size:
            total_rows = own[rows] + J[rows] @ Pss @ J[rows].swapaxes(-1, -2)
            K[np.ix_(rows, free)] = kernel.expected(
                mean[rows], total_rows, mean[free], cov_later[~correlated], quadrature=q
            )
        for ek, wk in zip(e, w, strict=True):
            shift_rows = J[rows] @ ek
            within = _shifted_gram(kernel, base_rows, mean[rows], own[rows], shift_rows, q)
            K[np.ix_(rows, rows)] += wk * within
            if tied.size:
                shift_later = JF[tied] @ ek
                block = _shifted_cross(
                    kernel,
                    base_rows,
                    mean[rows],
                    own[rows],
                    shift_rows,
                    base_later,
                    mean[later[tied]],
                    cov_later[tied],
                    shift_later,
                    q,
                )
                K[np.ix_(rows, later[tied])] += wk * block
        if later.size:
            K[np.ix_(later, rows)] = K[np.ix_(rows, later)].T
    return K


def _difference(kernel, mean, total, J, scan, P, q) -> np.ndarray:
    """The difference rule: each pair independent, with ``Sigma - C`` each (module notes)."""
    n = len(mean)
    iu, ju = np.triu_indices(n, k=1)
    K = np.zeros((n, n))
    Psym = _pair_pose_cov(P, scan[iu], scan[ju])  # [M, p, p]
    C = J[iu] @ Psym @ J[ju].swapaxes(-1, -2)
    C = 0.5 * (C + C.swapaxes(-1, -2))
    Si, Sj = _clip_psd(total[iu] - C), _clip_psd(total[ju] - C)
    K[iu, ju] = _pairwise_expected(kernel, mean[iu], Si, mean[ju], Sj, q)
    K[ju, iu] = K[iu, ju]
    return K


def _se_difference(kernel, mean, total, J, scan, P) -> np.ndarray:
    """The squared-exponential kernel's exact expectation over jointly Gaussian inputs:
    ``|I + L^-1 D|^(-1/2) exp(-m^T (L + D)^-1 m / 2)``, ``D = Sigma_i + Sigma_j - C_ij - C_ji``."""
    n, d = mean.shape
    lam = np.broadcast_to(np.asarray(kernel.lengthscale, dtype=float) ** 2, (d,))
    K = np.zeros((n, n))
    for s in np.unique(scan):
        rows = np.flatnonzero(scan == s)
        Pst = _pair_pose_cov(P, np.full(n, s), scan)  # [n, p, p]: P_{s, s_j}
        C = np.einsum("aik,bkl,bjl->abij", J[rows], Pst, J)  # C_ij, [n_s, n, d, d]
        D = total[rows][:, None] + total[None] - C - C.swapaxes(-1, -2)
        M = D + np.diag(lam)
        m = mean[rows][:, None] - mean[None]
        quad = np.einsum("abi,abi->ab", m, np.linalg.solve(M, m[..., None])[..., 0])
        K[rows] = kernel.variance * np.sqrt(np.prod(lam) / np.linalg.det(M)) * np.exp(-0.5 * quad)
    return 0.5 * (K + K.T)


# -- pieces ---------------------------------------------------------------------------------


def _checked(mean, own_cov, jacobian, scan, pose_cov):
    mean = np.asarray(mean, dtype=float)
    own = np.asarray(own_cov, dtype=float)
    J = np.asarray(jacobian, dtype=float)
    scan = np.asarray(scan)
    P = np.asarray(pose_cov, dtype=float)
    n, d = mean.shape
    if own.shape != (n, d, d) or J.ndim != 3 or J.shape[:2] != (n, d) or scan.shape != (n,):
        raise InputError(
            f"expected mean [N, d], own_cov [N, d, d], jacobian [N, d, p], scan [N]; got "
            f"{mean.shape}, {own.shape}, {J.shape}, {scan.shape}"
        )
    p = J.shape[2]
    if not np.issubdtype(scan.dtype, np.integer):
        raise InputError("scan: expected integers")
    n_scans = P.shape[0]
    if P.shape not in ((n_scans, p, p), (n_scans, n_scans, p, p)):
        raise InputError(
            f"pose_cov: expected [S, p, p] or [S, S, p, p] with p = {p}, got {P.shape}"
        )
    if n and (scan.min() < 0 or scan.max() >= n_scans):
        raise InputError(f"scan: indices must lie in [0, {n_scans})")
    return mean, own, J, scan.astype(np.int64), P


def _per_scan(P: np.ndarray) -> np.ndarray:
    """Each scan's own pose covariance ``[S, p, p]``."""
    if P.ndim == 4:
        idx = np.arange(P.shape[0])
        return P[idx, idx]
    return P


def _pair_pose_cov(P: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``P_{s_k t_k}`` ``[M, p, p]`` (zero between different scans of per-scan covariances)."""
    if P.ndim == 4:
        return P[s, t]
    return np.where((s == t)[:, None, None], P[s], 0.0)


def _psd_sqrt(cov: np.ndarray) -> np.ndarray:
    """``A`` with ``A A^T = cov`` ``[..., p, p]`` (singular matrices allowed)."""
    w, v = np.linalg.eigh(cov)
    return v * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


def _clip_psd(cov: np.ndarray) -> np.ndarray:
    """The nearest PSD matrices (negative eigenvalues, rounding's or a split's, set to 0)."""
    cov = 0.5 * (cov + cov.swapaxes(-1, -2))
    w, v = np.linalg.eigh(cov)
    if np.all(w >= 0):
        return cov
    return (v * np.clip(w, 0.0, None)[..., None, :]) @ v.swapaxes(-1, -2)


def _nodes(kernel, mu, S, q) -> NodeSet | None:
    """The quadrature nodes of ``N(mu, S)`` for a kernel that sums them itself, else None."""
    if not getattr(kernel, "fuses_nodes", False) or not len(mu):
        return None
    return q.node_set(mu, S, q.scale)


def _moved(nodes: NodeSet, shift: np.ndarray) -> NodeSet:
    """The nodes with each input's moved by its ``shift [n, d]``."""
    return NodeSet(
        nodes.X + np.repeat(shift, np.diff(nodes.offsets), axis=0), nodes.w, nodes.offsets
    )


def _shifted_gram(kernel, nodes, mu, S, shift, q) -> np.ndarray:
    """The independent expected Gram of ``N(mu + shift, S)`` (its diagonal left undefined)."""
    if nodes is not None:
        A = _moved(nodes, shift)
        if len(A.X) == A.n:  # every input a point
            return kernel(A.X)
        K = kernel.node_expectation(A, A, True)
        if K is not None:
            return K
    return kernel.expected(mu + shift, S, quadrature=q)


def _shifted_cross(kernel, na, mua, Sa, sa, nb, mub, Sb, sb, q) -> np.ndarray:
    """The independent expected kernel between ``N(mua + sa, Sa)`` and ``N(mub + sb, Sb)``."""
    if na is not None and nb is not None:
        A, B = _moved(na, sa), _moved(nb, sb)
        if len(A.X) == A.n and len(B.X) == B.n:
            return kernel(A.X, B.X)
        K = kernel.node_expectation(A, B, False)
        if K is not None:
            return K
    return kernel.expected(mua + sa, Sa, mub + sb, Sb, quadrature=q)


def _expected_diagonal(kernel, mean, cov, q) -> np.ndarray:
    """``E[k(x_i, x_i)]`` ``[N]`` over each input's marginal (the single expectation)."""
    if isinstance(kernel, SquaredExponentialKernel):
        return np.full(len(mean), float(kernel.variance))
    out = np.empty(len(mean))
    for g in q.groups(mean, cov, q.scale):
        out[g.index] = group_diagonal(kernel, g, False)
    return out


def _pairwise_expected(kernel, mu_a, S_a, mu_b, S_b, q) -> np.ndarray:
    """``E[k(x_a, x_b)]`` ``[M]`` of independent pairs ``N(mu_a[m], S_a[m])``,
    ``N(mu_b[m], S_b[m])``: each pair its own tensor Gauss-Hermite rule (node counts per axis
    by :class:`GaussHermite`), pairs with the same counts at once."""
    sd_a, V_a = principal_axes(S_a)
    sd_b, V_b = principal_axes(S_b)
    ca, cb = q._counts(sd_a, q.scale), q._counts(sd_b, q.scale)
    keys = np.concatenate([ca, cb], axis=1)
    out = np.empty(len(mu_a))
    d = mu_a.shape[1]
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    for g, key in enumerate(uniq):
        idx = np.flatnonzero(inverse.ravel() == g)
        xa, wa = product_rule(tuple(int(c) for c in key[:d]))
        xb, wb = product_rule(tuple(int(c) for c in key[d:]))
        step = max(1, _PAIRS // (len(wa) * len(wb)))
        for lo in range(0, idx.size, step):
            m = idx[lo : lo + step]
            A = mu_a[m, None] + np.einsum("mij,qj->mqi", V_a[m] * sd_a[m, None, :], xa)
            B = mu_b[m, None] + np.einsum("mij,qj->mqi", V_b[m] * sd_b[m, None, :], xb)
            k = _paired_kernel(kernel, A, B)  # [m, qa, qb]
            out[m] = np.einsum("mab,a,b->m", k, wa, wb)
    return out


def _paired_kernel(kernel, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``k(A[m, a], B[m, b])`` ``[M, Qa, Qb]``: each pair's nodes against its own only."""
    if isinstance(kernel, NeuralNetworkKernel):
        p = kernel._p(A.shape[-1])
        As, Bs = A * np.sqrt(p[1:]), B * np.sqrt(p[1:])
        ba = 1.0 + 2.0 * (p[0] + np.einsum("mqd,mqd->mq", As, As))
        bb = 1.0 + 2.0 * (p[0] + np.einsum("mqd,mqd->mq", Bs, Bs))
        u = 2.0 * (p[0] + np.einsum("mad,mbd->mab", As, Bs))
        u /= np.sqrt(ba[:, :, None] * bb[:, None, :])
        return kernel.variance * (2.0 / np.pi) * np.arcsin(np.clip(u, -1.0, 1.0))
    return np.stack([kernel(a, b) for a, b in zip(A, B, strict=True)])
