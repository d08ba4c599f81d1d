"""Pose uncertainty: dead reckoning with covariance propagation, and pose-graph optimisation.

Conventions. A pose is ``(x, y, theta)`` in the world frame; its covariance ``[3, 3]`` is of the
world-frame vector ``(x, y, theta)`` (what ``Scan.pose_cov`` holds). An odometry increment ``u``
from pose ``a`` to pose ``b = a (+) u`` is ``(dx, dy, dtheta)`` in ``a``'s frame; its covariance
is of that vector (additive noise on ``u``).

A g2o/GTSAM edge's information matrix is of the error ``e = t2v(z^-1 (x_i^-1 x_j))``, a
perturbation on the *right* of the measurement ``z``: ``x_i^-1 x_j = z (+) e``. To first order
``u = z + blockdiag(R(z_theta), 1) e``, so the increment covariance is
``J inv(information) J^T`` with ``J = blockdiag(R(z_theta), 1)`` (:func:`edge_covariance`); for
the isotropic x-y information of most data sets (Killian's included) the rotation changes nothing.

GTSAM returns a ``Pose2`` marginal covariance in the pose's tangent space: ``(x, y, theta)`` in the
pose's own (body) frame, since ``retract(xi) = pose * Exp(xi)``. :func:`body_to_world_cov` rotates
it into the world frame: ``C_world = J C_body J^T``, ``J = blockdiag(R(theta), 1)``.

Default odometry noise of a g2o graph: the file's own edge information. That is what the data
set's authors give, and what the optimiser uses, so the covariances before and after loop closure
are comparable. Killian's is the same for every step (sigma 0.045 m in x and y, 0.014 rad in
theta per ~0.5 m step), whether the robot moved or not; :func:`proportional_covs` gives a noise
that grows with the motion instead, to pass as ``increment_covs`` / ``odometry_covs``.
"""

from __future__ import annotations

import logging
import time
from typing import Any, Literal

import numpy as np

from gpom.core.geometry import compose, inverse, wrap_angle
from gpom.errors import GpomError, InputError
from gpom.io.log import Edge, Log, PoseGraph

__all__ = [
    "POSES",
    "POSE_COVARIANCES",
    "body_to_world_cov",
    "chain_conditional_covariances",
    "compose_jacobians",
    "conditional_covariances",
    "dead_reckoning",
    "edge_covariance",
    "first_visit_anchors",
    "graph_dead_reckoning",
    "optimize_pose_graph",
    "proportional_covs",
    "relative_increments",
    "select_poses",
]

POSES = ("given", "odometry", "corrected")
"""Where a log's poses come from (:func:`select_poses`): the log's, dead reckoning, GTSAM loop
closure."""
POSE_COVARIANCES = ("relative", "marginal")
"""What a pose's covariance is conditioned on: its first-visit anchor, or the first pose."""

logger = logging.getLogger(__name__)


def _rotation_jacobian(theta: np.ndarray) -> np.ndarray:
    """``blockdiag(R(theta), 1)``, shape ``[..., 3, 3]``."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros((*theta.shape, 3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def compose_jacobians(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of ``compose(a, b)`` with respect to ``a`` and to ``b``.

    Parameters
    ----------
    a, b : poses ``[..., 3]``, or ``[..., 6]`` (``x, y, z, roll, pitch, yaw``: central
        differences of the composition, the angles' differences wrapped).

    Returns
    -------
    (J_a, J_b) : each ``[..., 3, 3]`` (``[..., 6, 6]``).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a, b = np.broadcast_arrays(a, b)
    if a.shape[-1] == 6:
        return _numeric_jacobian(a, b, 0), _numeric_jacobian(a, b, 1)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    j_a = np.zeros((*a.shape[:-1], 3, 3))
    j_a[..., 0, 0] = j_a[..., 1, 1] = j_a[..., 2, 2] = 1.0
    j_a[..., 0, 2] = -s * b[..., 0] - c * b[..., 1]
    j_a[..., 1, 2] = c * b[..., 0] - s * b[..., 1]
    return j_a, _rotation_jacobian(a[..., 2])


_STEP = 1e-6  # central differences of a 6-DoF composition [m, rad]


def _numeric_jacobian(a: np.ndarray, b: np.ndarray, which: int) -> np.ndarray:
    """``d compose(a, b) / d (a or b)`` of 6-DoF poses ``[..., 6]`` by central differences."""
    out = np.empty((*a.shape, 6))
    for k in range(6):
        step = np.zeros(6)
        step[k] = _STEP
        args_hi, args_lo = [a, b], [a, b]
        args_hi[which], args_lo[which] = args_hi[which] + step, args_lo[which] - step
        d = compose(*args_hi) - compose(*args_lo)
        d[..., 3:] = wrap_angle(d[..., 3:])
        out[..., :, k] = d / (2.0 * _STEP)
    return out


def relative_increments(poses: np.ndarray) -> np.ndarray:
    """Increments ``u_k`` with ``poses[k+1] = poses[k] (+) u_k``: ``[K+1, 3] -> [K, 3]`` (6-DoF
    poses ``[K+1, 6] -> [K, 6]``)."""
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] not in (3, 6):
        raise InputError(f"relative_increments: expected poses [K+1, 3 or 6], got {poses.shape}")
    return compose(inverse(poses[:-1]), poses[1:])


def _as_cov(cov: float | np.ndarray, name: str, dim: int = 3) -> np.ndarray:
    cov = np.asarray(cov, dtype=float)
    if cov.ndim == 0:
        return float(cov) * np.eye(dim)
    if cov.shape != (dim, dim):
        raise InputError(f"{name}: expected a scalar or shape ({dim}, {dim}), got {cov.shape}")
    return cov


def dead_reckoning(
    increments: np.ndarray,
    increment_covs: np.ndarray | None = None,
    start: np.ndarray | None = None,
    start_cov: float | np.ndarray = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Compose odometry increments, propagating covariance to first order.

    ``x_{k+1} = x_k (+) u_k`` and ``C_{k+1} = J_a C_k J_a^T + J_b U_k J_b^T``, with the Jacobians
    of the composition with respect to the pose and to the increment (:func:`compose_jacobians`).

    Parameters
    ----------
    increments : ``[K, 3]`` increments ``(dx, dy, dtheta)``, each in the frame of the pose before
        (6-DoF: ``[K, 6]``, ``(dx, dy, dz, droll, dpitch, dyaw)``, the pose's 6-vector as
        :func:`gpom.core.geometry.compose` takes it).
    increment_covs : ``[K, 3, 3]`` (``[K, 6, 6]``) their covariances; None for exact increments.
    start : the first pose ``[3]`` (``[6]``; default the origin).
    start_cov : its covariance, ``[3, 3]`` (``[6, 6]``) or a scalar times the identity.

    Returns
    -------
    (poses, covs) : ``[K+1, 3]`` and ``[K+1, 3, 3]`` (6-DoF ``[K+1, 6]``, ``[K+1, 6, 6]``: of the
    world-frame 6-vector, as ``Scan.pose_cov``), world frame.
    """
    u = np.asarray(increments, dtype=float)
    if u.ndim != 2 or u.shape[1] not in (3, 6):
        raise InputError(f"dead_reckoning: expected increments [K, 3 or 6], got {u.shape}")
    k, dim = u.shape
    if increment_covs is None:
        q = np.zeros((k, dim, dim))
    else:
        q = np.asarray(increment_covs, dtype=float)
        if q.shape != (k, dim, dim):
            raise InputError(
                f"dead_reckoning: expected increment_covs [{k}, {dim}, {dim}], got {q.shape}"
            )
    start = np.zeros(dim) if start is None else np.asarray(start, dtype=float)
    if start.shape != (dim,):
        raise InputError(f"dead_reckoning: expected start [{dim}], got {start.shape}")
    if dim == 3:
        # The means in closed form: headings are cumulative sums, positions sums of rotated
        # steps.
        theta = start[2] + np.concatenate([[0.0], np.cumsum(u[:, 2])])
        c, s = np.cos(theta[:-1]), np.sin(theta[:-1])
        steps = np.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], axis=-1)
        poses = np.empty((k + 1, 3))
        poses[:, :2] = start[:2] + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
        poses[:, 2] = wrap_angle(theta)
    else:
        poses = np.empty((k + 1, 6))
        poses[0] = start
        for n in range(k):
            poses[n + 1] = compose(poses[n], u[n])
    # The covariances by the recursion, with every step's Jacobians computed at once.
    j_a, j_b = compose_jacobians(poses[:-1], u)
    added = j_b @ q @ np.swapaxes(j_b, -1, -2)
    covs = np.empty((k + 1, dim, dim))
    covs[0] = _as_cov(start_cov, "dead_reckoning: start_cov", dim)
    for n in range(k):
        covs[n + 1] = j_a[n] @ covs[n] @ j_a[n].T + added[n]
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    return poses, covs


def proportional_covs(
    increments: np.ndarray,
    trans: float = 0.05,
    rot: float = 0.05,
    rot_per_m: float = 0.01,
    min_std: tuple[float, float] = (0.005, 0.002),
) -> np.ndarray:
    """An odometry noise that grows with the motion: diagonal covariances ``[K, 3, 3]``.

    ``sigma_x = sigma_y = trans * d + min_std[0]`` and
    ``sigma_theta = rot * |dtheta| + rot_per_m * d + min_std[1]``, ``d = hypot(dx, dy)``.
    6-DoF increments ``[K, 6]``: ``[K, 6, 6]``, each of ``x, y, z`` as ``sigma_x`` with ``d``
    the 3-D step, each angle as ``sigma_theta`` with its own change.

    Parameters
    ----------
    increments : ``[K, 3]`` odometry increments.
    trans : translation std per metre travelled [m/m].
    rot : rotation std per radian turned [rad/rad].
    rot_per_m : rotation std per metre travelled [rad/m].
    min_std : floors ``(translation [m], rotation [rad])`` per increment.
    """
    u = np.asarray(increments, dtype=float)
    if u.ndim != 2 or u.shape[1] not in (3, 6):
        raise InputError(f"proportional_covs: expected increments [K, 3 or 6], got {u.shape}")
    if u.shape[1] == 6:
        d = np.linalg.norm(u[:, :3], axis=1)
        sd = np.empty((len(u), 6))
        sd[:, :3] = (trans * d + min_std[0])[:, None]
        sd[:, 3:] = rot * np.abs(wrap_angle(u[:, 3:])) + (rot_per_m * d + min_std[1])[:, None]
        return sd[:, :, None] * np.eye(6) * sd[:, None, :]
    d = np.hypot(u[:, 0], u[:, 1])
    s_xy = trans * d + min_std[0]
    s_th = rot * np.abs(wrap_angle(u[:, 2])) + rot_per_m * d + min_std[1]
    covs = np.zeros((u.shape[0], 3, 3))
    covs[:, 0, 0] = covs[:, 1, 1] = s_xy**2
    covs[:, 2, 2] = s_th**2
    return covs


def edge_covariance(edge: Edge) -> np.ndarray:
    """Covariance ``[3, 3]`` of an edge's increment vector, from its information matrix.

    ``J inv(information) J^T`` with ``J = blockdiag(R(z_theta), 1)`` (see the module notes).
    """
    j = _rotation_jacobian(edge.measurement[2])
    return j @ np.linalg.inv(edge.information) @ j.T


def _graph(source: Log | PoseGraph) -> PoseGraph:
    graph = source.graph if isinstance(source, Log) else source
    if graph is None:
        raise InputError(f"{getattr(source, 'source', 'log')}: has no pose graph")
    return graph


def _check_chain(graph: PoseGraph) -> None:
    chain = [(e.i, e.j) for e in graph.sequential]
    expected = [(k, k + 1) for k in range(graph.n_vertices - 1)]
    if chain != expected:
        missing = sorted(set(expected) - set(chain))[:5]
        raise InputError(
            "pose graph: the sequential edges do not chain every vertex to the next "
            f"({len(chain)} edges for {graph.n_vertices} vertices; missing e.g. {missing})"
        )


def graph_dead_reckoning(
    source: Log | PoseGraph,
    increment_covs: np.ndarray | None = None,
    start_cov: float | np.ndarray = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Dead reckoning along a pose graph's sequential (odometry) edges, from its first vertex.

    Parameters
    ----------
    source : a :class:`~gpom.io.Log` with a graph (g2o) or the :class:`~gpom.io.PoseGraph`.
    increment_covs : ``[V-1, 3, 3]`` odometry noise to use instead of the edges' information
        (e.g. :func:`proportional_covs` of the increments).
    start_cov : covariance of the first vertex.

    Returns
    -------
    (poses, covs) : ``[V, 3]`` and ``[V, 3, 3]``, by vertex (index scans with ``log.scan_vertex``).
    """
    graph = _graph(source)
    _check_chain(graph)
    increments = np.array([e.measurement for e in graph.sequential]).reshape(-1, 3)
    if increment_covs is None:
        increment_covs = np.array([edge_covariance(e) for e in graph.sequential]).reshape(-1, 3, 3)
    return dead_reckoning(increments, increment_covs, graph.vertices[0], start_cov)


def body_to_world_cov(poses: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """Rotate tangent-space (body-frame) pose covariances into the world frame.

    Parameters
    ----------
    poses : ``[..., 3]`` the poses.
    covs : ``[..., 3, 3]`` covariances of ``xi`` in ``pose * Exp(xi)`` (GTSAM's ``Pose2``).

    Returns
    -------
    ``[..., 3, 3]`` covariances of the world-frame ``(x, y, theta)``.
    """
    j = _rotation_jacobian(np.asarray(poses, dtype=float)[..., 2])
    out = j @ np.asarray(covs, dtype=float) @ np.swapaxes(j, -1, -2)
    return 0.5 * (out + np.swapaxes(out, -1, -2))


def _factor_graph(gtsam, graph: PoseGraph, odometry_covs, prior_cov, loops: bool = True):
    """GTSAM factors of a pose graph: a prior on the first vertex, one ``BetweenFactorPose2``
    per edge (the loops only with ``loops``)."""
    factors = gtsam.NonlinearFactorGraph()
    factors.add(
        gtsam.PriorFactorPose2(
            0,
            gtsam.Pose2(*graph.vertices[0]),
            gtsam.noiseModel.Gaussian.Covariance(_as_cov(prior_cov, "prior_cov")),
        )
    )
    for k, e in enumerate(graph.sequential):
        if odometry_covs is None:
            noise = gtsam.noiseModel.Gaussian.Information(e.information)
        else:  # increment covariance -> covariance of the right perturbation of z
            j = _rotation_jacobian(-e.measurement[2])
            noise = gtsam.noiseModel.Gaussian.Covariance(j @ odometry_covs[k] @ j.T)
        factors.add(gtsam.BetweenFactorPose2(e.i, e.j, gtsam.Pose2(*e.measurement), noise))
    for e in graph.loops if loops else ():
        noise = gtsam.noiseModel.Gaussian.Information(e.information)
        factors.add(gtsam.BetweenFactorPose2(e.i, e.j, gtsam.Pose2(*e.measurement), noise))
    return factors


def optimize_pose_graph(
    source: Log | PoseGraph,
    *,
    odometry_covs: np.ndarray | None = None,
    initial: Literal["odometry", "vertices"] | np.ndarray = "odometry",
    prior_cov: float | np.ndarray = 1e-6,
    max_iterations: int = 100,
) -> tuple[np.ndarray, np.ndarray]:
    """Optimise a 2D pose graph with GTSAM and return each pose with its marginal covariance.

    Factors: a prior on the first vertex (at its pose in the file), a ``BetweenFactorPose2`` per
    edge with the edge's information (``noiseModel.Gaussian.Information``); Levenberg-Marquardt
    from dead reckoning; marginals from ``gtsam.Marginals``, rotated into the world frame.

    Parameters
    ----------
    source : a :class:`~gpom.io.Log` with a graph, or the :class:`~gpom.io.PoseGraph`.
    odometry_covs : ``[V-1, 3, 3]`` increment covariances replacing the sequential edges'
        information (same convention as :func:`dead_reckoning`).
    initial : ``"odometry"`` (dead reckoning along the sequential edges), ``"vertices"`` (the
        file's vertex poses) or an array ``[V, 3]``.
    prior_cov : covariance of the prior on the first vertex (scalar times identity, or [3, 3]).
    max_iterations : Levenberg-Marquardt iteration limit.

    Returns
    -------
    (poses, covs) : ``[V, 3]`` optimised poses and ``[V, 3, 3]`` world-frame marginal
        covariances, by vertex.
    """
    try:
        import gtsam
    except ImportError:
        raise GpomError("pose-graph optimisation needs GTSAM: pip install gpom[slam]") from None
    graph = _graph(source)
    n = graph.n_vertices
    if isinstance(initial, str):
        if initial == "odometry":
            init = graph_dead_reckoning(graph)[0]
        elif initial == "vertices":
            init = graph.vertices
        else:
            raise InputError(f"optimize_pose_graph: unknown initial {initial!r}")
    else:
        init = np.asarray(initial, dtype=float)
    if init.shape != (n, 3):
        raise InputError(f"optimize_pose_graph: expected initial poses [{n}, 3], got {init.shape}")
    if odometry_covs is not None:
        odometry_covs = np.asarray(odometry_covs, dtype=float)
        if odometry_covs.shape != (len(graph.sequential), 3, 3):
            raise InputError(
                f"optimize_pose_graph: expected odometry_covs [{len(graph.sequential)}, 3, 3], "
                f"got {odometry_covs.shape}"
            )

    t0 = time.perf_counter()
    factors = _factor_graph(gtsam, graph, odometry_covs, prior_cov)
    values = gtsam.Values()
    for k in range(n):
        values.insert(k, gtsam.Pose2(*init[k]))

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    optimizer = gtsam.LevenbergMarquardtOptimizer(factors, values, params)
    result = optimizer.optimize()
    t1 = time.perf_counter()
    poses = np.array([[p.x(), p.y(), p.theta()] for p in (result.atPose2(k) for k in range(n))])
    marginals = gtsam.Marginals(factors, result)
    body = np.array([marginals.marginalCovariance(k) for k in range(n)])
    covs = body_to_world_cov(poses, body)
    logger.info(
        "pose graph: %d vertices, %d edges; error %.4g -> %.4g in %d iterations (%.2f s), "
        "marginals %.2f s",
        n,
        len(graph.sequential) + len(graph.loops),
        factors.error(values),
        factors.error(result),
        optimizer.iterations(),
        t1 - t0,
        time.perf_counter() - t1,
    )
    return poses, covs


# -- uncertainty relative to the map already there --------------------------------------------
#
# A pose graph's marginal covariances are relative to its first vertex (the prior that fixes the
# gauge). Far from it they are large even after loop closure (Killian: a few metres, from the
# uncertain heading of the whole map about vertex 0), yet a displacement shared by every scan of
# a neighbourhood does not blur a local map. A GP with independent uncertain inputs cannot tell
# the two apart: given those marginals, it blurs every wall by metres. What decides whether a
# scan agrees with the map around it is its pose uncertainty *relative to the scans it overlaps
# with*. :func:`first_visit_anchors` picks, for each scan, the earliest scan near it (the part of
# the map that was there first); :func:`conditional_covariances` gives the covariance of each
# pose given its anchor's: small where sequential edges or loop closures tie the two, large
# where only a long stretch of odometry does (a revisit before loop closure).


def first_visit_anchors(poses: np.ndarray, radius: float = 5.0) -> np.ndarray:
    """For each pose, the index of the earliest pose within ``radius`` [m] of it (itself if none
    is earlier), in the same pose estimate: the scan whose part of the map a later scan of the
    same place is measured against. ``poses [V, 3]`` (6-DoF ``[V, 6]``: distances in 3-D) in time
    order -> ``[V]`` indices."""
    from scipy.spatial import cKDTree

    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] not in (3, 6) or len(poses) == 0:
        raise InputError(f"first_visit_anchors: expected poses [V, 3 or 6], got {poses.shape}")
    if not radius > 0:
        raise InputError(f"first_visit_anchors: radius must be > 0, got {radius}")
    xyz = poses[:, : 2 if poses.shape[1] == 3 else 3]
    near = cKDTree(xyz).query_ball_point(xyz, float(radius))
    return np.array([min(found) for found in near], dtype=np.int64)


def chain_conditional_covariances(
    poses: np.ndarray, covs: np.ndarray, anchors: np.ndarray
) -> np.ndarray:
    """World-frame covariance of each pose of a dead-reckoning chain given its anchor's:
    ``C_k - F C_a F^T``, ``F`` the Jacobian of pose ``k`` with respect to the earlier pose ``a``
    (the increments between them are independent of ``a``). ``poses [V, 3]``, ``covs
    [V, 3, 3]`` as :func:`dead_reckoning` returns them (6-DoF: ``[V, 6]``, ``[V, 6, 6]``),
    ``anchors [V]`` with ``anchors[k] <= k`` -> ``[V, 3, 3]`` (``[V, 6, 6]``); zero where a pose
    is its own anchor."""
    poses = np.asarray(poses, dtype=float)
    covs = np.asarray(covs, dtype=float)
    anchors = np.asarray(anchors, dtype=np.int64)
    n = len(poses)
    dim = poses.shape[1] if poses.ndim == 2 else 0
    if (
        dim not in (3, 6)
        or poses.shape != (n, dim)
        or covs.shape != (n, dim, dim)
        or anchors.shape != (n,)
    ):
        raise InputError(
            "chain_conditional_covariances: expected poses [V, 3 or 6], covs [V, d, d], "
            f"anchors [V]; got {poses.shape}, {covs.shape}, {anchors.shape}"
        )
    if n and (anchors.min() < 0 or np.any(anchors > np.arange(n))):
        raise InputError("chain_conditional_covariances: each anchor must be an earlier pose")
    if dim == 6:  # pose k = pose a (+) their fixed relative pose
        rel = compose(inverse(poses[anchors]), poses)
        f = compose_jacobians(poses[anchors], rel)[0]
    else:
        f = np.tile(np.eye(3), (n, 1, 1))
        f[:, 0, 2] = -(poses[:, 1] - poses[anchors, 1])
        f[:, 1, 2] = poses[:, 0] - poses[anchors, 0]
    out = covs - f @ covs[anchors] @ np.swapaxes(f, -1, -2)
    out[anchors == np.arange(n)] = 0.0
    return _clip_psd(out)


def conditional_covariances(
    source: Log | PoseGraph,
    poses: np.ndarray,
    anchors: np.ndarray,
    *,
    loops: bool = True,
    odometry_covs: np.ndarray | None = None,
    prior_cov: float | np.ndarray = 1e-6,
) -> np.ndarray:
    """World-frame covariance of each pose given its anchor's, ``Cov(x_k | x_anchors[k])``.

    With loops: GTSAM's joint marginal of each anchor with the poses it anchors, linearised at
    ``poses`` (the optimised poses), conditioned on the anchor in the tangent space and rotated
    into the world frame. Without loops (the odometry chain) the same thing in closed form:
    dead reckoning's propagation from the anchor, ``C_k - F C_a F^T`` with ``F`` the Jacobian
    of pose ``k`` with respect to pose ``a``, at the dead-reckoned poses (the chain's optimum;
    ``poses`` is then only checked). Neither depends on the prior that fixes the gauge. Zero
    where a pose is its own anchor.

    Parameters
    ----------
    source : a :class:`~gpom.io.Log` with a graph, or the :class:`~gpom.io.PoseGraph`.
    poses : ``[V, 3]`` the linearisation point (with loops).
    anchors : ``[V]`` the anchor of each pose (:func:`first_visit_anchors`).
    loops : use the loop-closure edges (False: the odometry chain only).
    odometry_covs, prior_cov : as in :func:`optimize_pose_graph`.

    Returns
    -------
    ``[V, 3, 3]`` covariances.
    """
    graph = _graph(source)
    n = graph.n_vertices
    poses = np.asarray(poses, dtype=float)
    anchors = np.asarray(anchors, dtype=np.int64)
    if poses.shape != (n, 3):
        raise InputError(f"conditional_covariances: expected poses [{n}, 3], got {poses.shape}")
    if anchors.shape != (n,) or (n and (anchors.min() < 0 or anchors.max() >= n)):
        raise InputError(f"conditional_covariances: expected anchors [{n}] in [0, {n})")
    t0 = time.perf_counter()
    if not loops:  # the chain: dead reckoning's propagation from the anchor, in closed form
        dr, covs = graph_dead_reckoning(graph, odometry_covs, start_cov=prior_cov)
        return chain_conditional_covariances(dr, covs, anchors)
    try:
        import gtsam
    except ImportError:
        raise GpomError("conditional covariances need GTSAM: pip install gpom[slam]") from None
    factors = _factor_graph(gtsam, graph, odometry_covs, prior_cov, loops=loops)
    values = gtsam.Values()
    for k in range(n):
        values.insert(k, gtsam.Pose2(*poses[k]))
    marginals = gtsam.Marginals(factors, values)
    body = np.zeros((n, 3, 3))
    order = np.argsort(anchors, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(anchors[order]) != 0])
    for group in np.split(order, starts[1:]):
        a = int(anchors[group[0]])
        members = [int(k) for k in group if k != a]
        if not members:
            continue
        joint = marginals.jointMarginalCovariance(gtsam.KeyVector([a, *members])).fullMatrix()
        s_aa, s_ak, s_kk = joint[:3, :3], joint[:3, 3:], joint[3:, 3:]
        cond = s_kk - s_ak.T @ np.linalg.solve(s_aa, s_ak)
        body[members] = np.array(
            [cond[3 * m : 3 * m + 3, 3 * m : 3 * m + 3] for m in range(len(members))]
        )
    logger.info(
        "conditional covariances of %d poses on %d anchors: %.2f s",
        n,
        len(starts),
        time.perf_counter() - t0,
    )
    return _clip_psd(body_to_world_cov(poses, body))


def _clip_psd(covs: np.ndarray) -> np.ndarray:
    """Symmetric, with the tiny negative eigenvalues that rounding leaves set to zero."""
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    w, v = np.linalg.eigh(covs)
    covs = (v * np.clip(w, 0.0, None)[..., None, :]) @ np.swapaxes(v, -1, -2)
    return 0.5 * (covs + np.swapaxes(covs, -1, -2))


# -- which poses a log is mapped with ------------------------------------------------------------
def select_poses(
    log: Log,
    poses: str,
    odometry_noise: Any = None,
    covariance: str = "relative",
    anchor_radius: float = 5.0,
) -> Log:
    """The log with the poses asked for.

    ``given``: the log's poses and covariances (zero unless the log carries them).
    ``odometry``: dead reckoning with propagated covariances, along the pose graph's odometry
    edges (g2o; the edges' information as noise) or through the scans' own poses in time order
    (CARMEN, ROS: they are odometry), with ``odometry_noise`` (its ``trans``, ``rot`` and
    ``rot_per_m``, as :func:`proportional_covs` takes them: a
    :class:`gpom.config.OdometryNoise`; None: that function's defaults).
    ``corrected``: the pose graph optimised by GTSAM (loop closure).

    ``covariance`` (odometry and corrected): ``"relative"``, each pose's covariance given the
    earliest pose within ``anchor_radius`` metres of it (:func:`first_visit_anchors`,
    :func:`conditional_covariances`): how uncertain a scan is against the part of
    the map that was there first, which is what blurs a map; ``"marginal"``, the covariance
    relative to the first pose, which grows with the whole map's heading uncertainty and blurs
    large maps by metres (Killian: median sigma 3.7 m after loop closure).
    """
    if poses not in POSES:
        raise InputError(f"poses: expected {', '.join(POSES)}, got {poses!r}")
    if covariance not in POSE_COVARIANCES:
        raise InputError(
            f"pose_covariance: expected {' or '.join(POSE_COVARIANCES)}, got {covariance!r}"
        )
    if poses == "given":
        return log
    if len(log) == 0:
        raise InputError(f"{log.source}: the log has no scans")
    relative = covariance == "relative"
    graph = log.graph is not None and log.scan_vertex is not None
    if poses == "odometry" and graph:
        p, c = graph_dead_reckoning(log)
        if relative:
            c = conditional_covariances(log, p, first_visit_anchors(p, anchor_radius), loops=False)
        return log.with_poses(p[log.scan_vertex], c[log.scan_vertex])
    if poses == "odometry":
        increments = relative_increments(log.poses)
        if odometry_noise is None:  # proportional_covs' defaults
            covs = proportional_covs(increments)
        else:
            noise = odometry_noise
            covs = proportional_covs(increments, noise.trans, noise.rot, noise.rot_per_m)
        p, c = dead_reckoning(increments, covs, start=log.poses[0])
        if relative:
            c = chain_conditional_covariances(p, c, first_visit_anchors(p, anchor_radius))
        return log.with_poses(p, c)
    if not graph:
        raise InputError(
            f"{log.source}: poses 'corrected' needs a pose graph with loop closures (a g2o "
            f"log); this {log.format} log has none: use --poses given or --poses odometry"
        )
    if not log.graph.loops:
        logger.warning("%s: the pose graph has no loop closures", log.source)
    p, c = optimize_pose_graph(log)
    if relative:
        c = conditional_covariances(log, p, first_visit_anchors(p, anchor_radius))
    return log.with_poses(p[log.scan_vertex], c[log.scan_vertex])
