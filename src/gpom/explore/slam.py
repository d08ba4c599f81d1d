"""The explorer's SLAM: a pose graph of its odometry and of the loops it closes by matching scans.

A robot that explores comes back to places it has seen; its odometry has drifted meanwhile, so
the second look at a room disagrees with the first, and a map in the odometry frame draws the
room twice. :class:`ScanGraph` keeps the graph a SLAM front end keeps: one vertex per scan, an
odometry edge between consecutive scans (the commanded increment, with the motion model's
covariance), and a loop edge wherever a scan matches an earlier one.

- **Candidates** (:meth:`ScanGraph.loop_candidates`): earlier scans, at least ``min_gap`` scans
  back along the chain, whose estimated position lies within ``radius`` metres of the new scan's
  plus three standard deviations of the new scan's position (its marginal covariance: at least
  the drift the chain allows between the two).
- **Verification** (:func:`match_scan`): the new scan's hits are matched to those of the
  candidate and its neighbours along the chain (a local map in the candidate's frame) by
  point-to-line ICP (Gauss-Newton on the distances of the points to the reference's local lines,
  Huber-weighted), from the chain's estimate of their relative pose. A match is kept when most of
  the scan's points find a line within ``max_distance``, the geometry constrains all three
  degrees of freedom (a corridor's walls leave the motion along it free: rejected), and the
  matched relative pose is consistent with the chain's estimate (a Mahalanobis distance under
  the chain's relative covariance and the match's, below the 99.9 % point of chi-squared with
  three degrees of freedom).
- **The graph** is solved by GTSAM (:func:`gpom.poses.optimize_pose_graph`: Levenberg-Marquardt,
  marginals) each time a loop is added. An explorer's graph has a vertex a step, a few hundred
  of them, and a loop is added every few metres at most: a batch solve costs milliseconds, and
  gives the same optimum iSAM2 tracks incrementally. Between loops, a new scan's pose is the last
  estimate composed with its odometry increment.

The ICP here is written by hand: SciPy's KD-tree finds the correspondences; no lean, maintained
Python package matches planar laser scans (Open3D's and small_gicp's ICP are 3-D and heavy
dependencies, CSM/PLICP are C libraries without kept bindings).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from gpom.core.geometry import compose, inverse, wrap_angle
from gpom.errors import InputError
from gpom.io.log import Edge, PoseGraph
from gpom.poses import (
    body_to_world_cov,
    chain_conditional_covariances,
    compose_jacobians,
    conditional_covariances,
    optimize_pose_graph,
)

__all__ = ["CHI2_3_999", "Match", "ScanGraph", "match_scan", "to_frame"]

#: The 99.9 % point of chi-squared with three degrees of freedom: a loop whose matched relative
#: pose is farther than this (squared Mahalanobis) from the chain's estimate is rejected.
CHI2_3_999 = 16.266

#: Floor of a loop edge's standard deviations (translation [m], heading [rad]): ICP's own
#: covariance (its residuals through its Hessian) is optimistic where the scans' points are
#: few or the world is not quite lines.
MATCH_FLOOR = (0.02, 0.005)


@dataclass(frozen=True)
class Match:
    """A scan matched to a reference (:func:`match_scan`).

    Attributes
    ----------
    pose : ``[3]`` the scan's pose in the reference's frame.
    covariance : ``[3, 3]`` its covariance (in that frame, as an odometry increment's).
    inliers : share of the scan's points within ``max_distance`` of a reference line.
    rmse : root mean square of the inliers' point-to-line distances [m].
    min_eigenvalue : the smallest eigenvalue of the information per matched point (the
        Hessian of the mean squared distance, heading in metres at the scan's mean range): small
        where the geometry leaves a direction free.
    iterations : Gauss-Newton iterations taken.
    """

    pose: np.ndarray
    covariance: np.ndarray
    inliers: float
    rmse: float
    min_eigenvalue: float
    iterations: int


def _turned(cov: np.ndarray, theta: float) -> np.ndarray:
    """A pose covariance ``[3, 3]`` in a frame turned by ``theta``:
    ``blockdiag(R(theta), 1) cov blockdiag(R(theta), 1)^T``."""
    return body_to_world_cov(np.array([0.0, 0.0, theta]), cov)


def to_frame(frame: np.ndarray, pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points ``[N, 2]`` given in the frame of ``pose [3]``, expressed in the frame of ``frame
    [3]`` (both world poses)."""
    rel = compose(inverse(frame), pose)
    c, s = np.cos(rel[2]), np.sin(rel[2])
    p = np.asarray(points, dtype=float)
    return np.column_stack([rel[0] + c * p[:, 0] - s * p[:, 1], rel[1] + s * p[:, 0] + c * p[:, 1]])


def _normals(points: np.ndarray, tree: cKDTree, k: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals ``[N, 2]`` of the local lines through each reference point (the smallest
    principal axis of its ``k`` nearest neighbours) and whether that neighbourhood is a line
    (its smaller principal spread under a third of the larger)."""
    k = min(k, len(points))
    _, idx = tree.query(points, k=k)
    idx = np.asarray(idx).reshape(len(points), -1)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb) / k
    w, v = np.linalg.eigh(cov)  # ascending
    line = w[:, 0] <= (w[:, 1] / 9.0)
    return v[:, :, 0], line


def match_scan(
    reference: np.ndarray,
    points: np.ndarray,
    initial: np.ndarray,
    *,
    max_distance: float = 0.3,
    iterations: int = 30,
    tolerance: float = 1e-5,
    huber: float = 0.05,
) -> Match:
    """Point-to-line ICP: the pose of a scan in a reference frame.

    Parameters
    ----------
    reference : ``[N, 2]`` points in the reference frame (a scan's hits, or several scans' in
        one frame).
    points : ``[M, 2]`` the scan's hits in its own frame.
    initial : ``[3]`` the first guess of the scan's pose in the reference frame.
    max_distance : correspondences farther than this [m] are outliers (not matched).
    iterations, tolerance : Gauss-Newton steps at most, and the step size (metres, and radians
        at 1 m) below which it stops.
    huber : the Huber loss's corner [m] (a point farther from its line counts linearly).

    Returns
    -------
    :class:`Match`.
    """
    reference = np.asarray(reference, dtype=float)
    points = np.asarray(points, dtype=float)
    pose = np.asarray(initial, dtype=float).copy()
    if reference.ndim != 2 or reference.shape[1] != 2 or points.ndim != 2 or points.shape[1] != 2:
        raise InputError(
            f"match_scan: expected reference [N, 2] and points [M, 2], got {reference.shape} "
            f"and {points.shape}"
        )
    if pose.shape != (3,):
        raise InputError(f"match_scan: expected initial [3], got {pose.shape}")
    empty = Match(pose, np.full((3, 3), np.inf), 0.0, np.inf, 0.0, 0)
    if len(reference) < 3 or len(points) < 3:
        return empty
    tree = cKDTree(reference)
    normals, line = _normals(reference, tree)
    scale = max(float(np.median(np.hypot(*points.T))), 1e-3)  # heading in metres at this range
    done = 0
    H = np.zeros((3, 3))
    r = np.zeros(0)
    inlier = np.zeros(len(points), dtype=bool)
    # coarse to fine: correspondences within 4, then 2, then 1 times max_distance, so that a
    # guess a few decimetres off (the drift of a long chain) still finds its walls
    for gate in max_distance * np.array([4.0, 2.0, 1.0]):
        for _ in range(iterations):
            done += 1
            c, s = np.cos(pose[2]), np.sin(pose[2])
            moved = np.column_stack(
                [
                    pose[0] + c * points[:, 0] - s * points[:, 1],
                    pose[1] + s * points[:, 0] + c * points[:, 1],
                ]
            )
            dist, nearest = tree.query(moved, distance_upper_bound=gate)
            inlier = np.isfinite(dist)
            nearest = np.where(inlier, nearest, 0)
            inlier &= line[nearest]
            if inlier.sum() < 3:
                return empty
            n = normals[nearest[inlier]]
            p = points[inlier]
            r = np.einsum("ni,ni->n", n, moved[inlier] - reference[nearest[inlier]])
            # d(R p)/d theta
            dp = np.column_stack([-s * p[:, 0] - c * p[:, 1], c * p[:, 0] - s * p[:, 1]])
            J = np.column_stack([n, np.einsum("ni,ni->n", n, dp)])
            w = np.minimum(1.0, huber / np.maximum(np.abs(r), 1e-12))
            H = (J * w[:, None]).T @ J
            g = (J * w[:, None]).T @ r
            try:
                step = -np.linalg.solve(H + 1e-9 * np.eye(3), g)
            except np.linalg.LinAlgError:
                return empty
            pose = pose + step
            pose[2] = float(wrap_angle(pose[2]))
            if np.hypot(step[0], step[1]) < tolerance and abs(step[2]) < tolerance:
                break
    m = int(inlier.sum())
    rmse = float(np.sqrt(np.mean(r**2)))
    info = H / max(m, 1)
    scaled = info * np.array([1.0, 1.0, 1.0 / scale])[:, None] * np.array([1.0, 1.0, 1.0 / scale])
    min_eig = float(np.linalg.eigvalsh(scaled)[0])
    sigma2 = max(rmse, 1e-3) ** 2
    cov = sigma2 * np.linalg.pinv(H)
    floor = np.diag(np.square([MATCH_FLOOR[0], MATCH_FLOOR[0], MATCH_FLOOR[1]]))
    return Match(pose, cov + floor, m / len(points), rmse, min_eig, done)


@dataclass
class ScanGraph:
    """A planar pose graph with a vertex per scan (module docstring).

    Parameters
    ----------
    start : the first scan's pose ``[3]`` (the graph's gauge: fixed there).
    radius : a loop candidate lies within this many metres of the new scan (plus three
        standard deviations of the new scan's position, its marginal).
    min_gap : ... and at least this many scans back along the chain.
    max_distance, min_inliers, min_eigenvalue : a match's correspondence distance [m], the
        share of the scan's points it must match, and the smallest information per point it
        must have (:class:`Match`) to be kept.
    neighbours : scans on each side of the candidate whose hits join its reference.

    Attributes
    ----------
    poses_ : ``[V, 3]`` the current estimate of every scan's pose.
    covs_ : ``[V, 3, 3]`` their marginal covariances (world frame; given the first pose).
    loops_ : the loop edges added, as :class:`~gpom.io.log.Edge`.
    increments_, increment_covs_ : each odometry edge's increment ``[3]`` and its covariance
        ``[3, 3]`` (the frame of the pose before), in scan order.
    """

    start: np.ndarray
    radius: float = 2.0
    min_gap: int = 20
    max_distance: float = 0.3
    min_inliers: float = 0.6
    min_eigenvalue: float = 0.01
    neighbours: int = 2
    poses_: np.ndarray = field(init=False)
    covs_: np.ndarray = field(init=False)
    loops_: list[Edge] = field(init=False, default_factory=list)
    increments_: list[np.ndarray] = field(init=False, default_factory=list)
    increment_covs_: list[np.ndarray] = field(init=False, default_factory=list)
    # the last solve's last vertex, and the conditional of its pose given each anchor asked for
    _solved: int | None = field(init=False, default=None, repr=False)
    _given: dict[int, np.ndarray] = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.start = np.asarray(self.start, dtype=float).reshape(3)
        self.poses_ = self.start[None].copy()
        self.covs_ = np.zeros((1, 3, 3))

    def __len__(self) -> int:
        return len(self.poses_)

    def add_odometry(self, increment: np.ndarray, covariance: np.ndarray) -> np.ndarray:
        """A new scan ``increment [3]`` (in the frame of the one before) from the last, with the
        increment's ``covariance [3, 3]``; returns its estimated pose (the last estimate composed
        with the increment; its marginal propagated to first order)."""
        u = np.asarray(increment, dtype=float).reshape(3)
        q = np.asarray(covariance, dtype=float).reshape(3, 3)
        last, cov = self.poses_[-1], self.covs_[-1]
        pose = compose(last, u)
        ja, jb = compose_jacobians(last, u)
        self.increments_.append(u)
        self.increment_covs_.append(q)
        self.poses_ = np.vstack([self.poses_, pose])
        self.covs_ = np.concatenate([self.covs_, (ja @ cov @ ja.T + jb @ q @ jb.T)[None]])
        return pose

    def graph(self) -> PoseGraph:
        """The graph as :class:`~gpom.io.log.PoseGraph` (vertices at the current estimate)."""
        seq = []
        for k, (u, q) in enumerate(zip(self.increments_, self.increment_covs_, strict=True)):
            seq.append(Edge(k, k + 1, u, np.linalg.pinv(q)))
        n = len(self.poses_)
        return PoseGraph(self.poses_.copy(), np.arange(n), seq, list(self.loops_))

    def odometry_covs(self) -> np.ndarray:
        """The odometry edges' increment covariances ``[V-1, 3, 3]`` (a floor on each: a turn
        on the spot has no translation noise, and the factor must stay proper)."""
        q = np.array(self.increment_covs_).reshape(-1, 3, 3)
        return q + np.diag([1e-10, 1e-10, 1e-12])

    def _chain(self, i: int, j: int) -> np.ndarray:
        """Covariance of pose ``j`` given pose ``i`` where only odometry joins them (``j``
        later, no loop touching the poses between)."""
        pair = [i, j]
        return chain_conditional_covariances(self.poses_[pair], self.covs_[pair], np.zeros(2))[1]

    def relative_covariance(self, i: int, j: int) -> np.ndarray:
        """Covariance of pose ``j`` given pose ``i`` (``i < j``) along the graph (world frame):
        the chain's in closed form while no loop is closed; after, the solved graph's
        conditional of its last pose given ``i`` (GTSAM's joint marginals, once per anchor and
        solve), carried on along the odometry since, ``F C F^T`` plus the chain's own."""
        last = self._solved
        if not self.loops_ or last is None or i >= last:
            return self._chain(i, j)
        given = self._given.get(i)
        if given is None:
            anchors = np.arange(last + 1)
            anchors[last] = i
            graph = self.graph()
            head = PoseGraph(
                graph.vertices[: last + 1],
                graph.vertex_ids[: last + 1],
                graph.sequential[:last],
                [e for e in graph.loops if max(e.i, e.j) <= last],
            )
            given = conditional_covariances(
                head, self.poses_[: last + 1], anchors, odometry_covs=self.odometry_covs()[:last]
            )[last]
            self._given[i] = given
        f = np.eye(3)
        f[0, 2] = -(self.poses_[j, 1] - self.poses_[last, 1])
        f[1, 2] = self.poses_[j, 0] - self.poses_[last, 0]
        out = f @ given @ f.T + (self._chain(last, j) if j > last else 0.0)
        return 0.5 * (out + out.T)

    def conditional_covariances(self, anchors: np.ndarray) -> np.ndarray:
        """Each pose's covariance given its anchor's ``[V, 3, 3]`` (world frame) along the whole
        graph, loops included (:func:`gpom.poses.conditional_covariances`)."""
        return conditional_covariances(
            self.graph(),
            self.poses_,
            np.asarray(anchors, dtype=np.int64),
            loops=bool(self.loops_),
            odometry_covs=self.odometry_covs(),
        )

    def loop_candidates(self, k: int | None = None) -> np.ndarray:
        """Earlier scans that may see what scan ``k`` (default: the last) sees, nearest first
        (module docstring)."""
        k = len(self.poses_) - 1 if k is None else int(k)
        if k < self.min_gap:
            return np.zeros(0, dtype=np.int64)
        earlier = self.poses_[: k - self.min_gap + 1]
        d = np.hypot(*(earlier[:, :2] - self.poses_[k, :2]).T)
        spread = np.sqrt(max(float(np.trace(self.covs_[k, :2, :2])), 0.0))
        near = np.flatnonzero(d <= self.radius + 3.0 * spread)
        return near[np.argsort(d[near], kind="stable")]

    def try_loop(self, k: int, j: int, hits: list[np.ndarray]) -> tuple[Match, bool, float]:
        """Match scan ``k``'s hits to scan ``j``'s and its neighbours' (``hits[i]`` each scan's
        hits ``[N_i, 2]`` in its own frame, at the current estimates); returns the match,
        whether it is kept (module docstring) and its squared Mahalanobis distance from the
        chain's estimate."""
        lo, hi = max(0, j - self.neighbours), min(k - self.min_gap, j + self.neighbours)
        ref = [to_frame(self.poses_[j], self.poses_[i], hits[i]) for i in range(lo, hi + 1)]
        reference = np.concatenate(ref) if ref else np.zeros((0, 2))
        guess = compose(inverse(self.poses_[j]), self.poses_[k])
        match = match_scan(reference, hits[k], guess, max_distance=self.max_distance)
        if not np.all(np.isfinite(match.covariance)):
            return match, False, np.inf
        # the chain's relative covariance, in j's frame (the match's)
        rel = self.relative_covariance(j, k)
        rel_j = _turned(rel, -self.poses_[j, 2])
        e = match.pose - guess
        e[2] = float(wrap_angle(e[2]))
        try:
            d2 = float(e @ np.linalg.solve(rel_j + match.covariance, e))
        except np.linalg.LinAlgError:
            d2 = np.inf
        kept = (
            match.inliers >= self.min_inliers
            and match.min_eigenvalue >= self.min_eigenvalue
            and d2 <= CHI2_3_999
        )
        return match, bool(kept), d2

    def add_loop(self, j: int, k: int, match: Match) -> np.ndarray:
        """Add the loop edge ``j -> k`` of ``match`` and solve the graph; returns the new
        estimates ``[V, 3]`` (also :attr:`poses_`, with :attr:`covs_`)."""
        z = np.asarray(match.pose, dtype=float)
        # the match's covariance is in j's frame (an increment's); the edge's error is in the
        # measured pose's frame
        info = np.linalg.inv(_turned(match.covariance, -z[2]))
        self.loops_.append(Edge(int(j), int(k), z, 0.5 * (info + info.T)))
        poses, covs = optimize_pose_graph(
            self.graph(), odometry_covs=self.odometry_covs(), initial=self.poses_
        )
        self.poses_, self.covs_ = poses, covs
        self._solved, self._given = len(poses) - 1, {}  # relative_covariance's
        return poses
