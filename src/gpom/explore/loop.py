"""Closed-loop exploration in the 2-D simulator: scan, update the map, choose a goal, drive.

:func:`explore` drives a disc robot through a :class:`~gpom.sim.worlds.World`:

1. ``n_initial`` scans at the start pose (turning on the spot) fit the map: the GP map
   (:class:`~gpom.core.mapper.GPOccupancyMap`, ``fit``) or the log-odds grid
   (:class:`IncrementalGrid`). The GP map needs hits and free space: while no scan has a hit
   (nothing within the laser's range, as at the start of a street), it waits (:func:`first_fit`) and
   the GP explorer decides on the log-odds grid of the same scans (``gp-variance`` with the grid's
   entropy);
2. a *decision*: the map is sampled on the decision raster (``resolution``, over the world's
   extent, the search area) and the policy picks a goal (:data:`POLICIES`;
   :func:`~gpom.explore.planning.next_best_view`, or a random frontier);
3. the robot follows the planned cell path in steps of ``step_m`` metres, scanning after every
   step and adding the scan to the map (``GPOccupancyMap.update``: only touched tiles refit);
4. it decides again when the goal is reached, when the path is blocked, or every
   ``replan_every`` steps. It goes on while a frontier it can reach is left
   (:func:`~gpom.explore.frontiers.frontiers` with ``frontier_gap`` and ``frontier_width``;
   goals moved onto the nearest reachable cell, :func:`~gpom.explore.planning.next_best_view`):
   when the policy's best gain falls below ``min_gain`` times the first decision's (its gains
   no longer tell views apart), the robot drives to the nearest reachable frontier instead. A
   goal the robot could not drive towards, made no headway to, or reached and would choose
   again is excluded (``blacklist_radius``). It stops when the budget (metres driven) is spent
   (``"budget"``), when no frontier is left (``"explored"``), or when frontiers are left but
   none can be reached (``"unreachable"``).

**The way back.** The cells the robot's centre has passed (its odometry track) are free and
traversable for the planner whatever the map and the radius, except near what blocked a step:
the robot fitted there, and a door it came through must not close behind it when the map's
walls grow a cell thicker as it sees them again, or a GP map's door jambs spread over the
doorway (on real floor plans, and on a 40 m x 30 m one, a robot otherwise ended up shut in a
room, or in a pocket of clutter, with every frontier out of reach).

**Motion and odometry.** A step turns the robot towards the next point of its path and drives
``d <= step_m`` metres. The odometry integrates the commanded motion; the true motion adds
``N(0, trans^2 d)`` along and across the heading and ``N(0, rot^2 d)`` to the heading
(``odometry_noise = (trans [m / sqrt m], rot [rad / sqrt m])``); a turn on the spot adds
``N(0, (rot / 10)^2)``. Scans are simulated at the true pose and told the odometry pose with its
covariance given the first scan of its place (``pose_covariance="relative"``: the dead-reckoned
covariance, :func:`odometry_covariance`, conditioned on the pose of the first scan within
``anchor_radius``; the robot knows its odometry's noise, so the GP spreads each scan's points
by how far its pose may have drifted since it was first there, as ``gpom map`` does by
default). With ``loop_closure`` (the default) the robot keeps a pose graph and closes loops by
matching scans (:mod:`gpom.explore.slam`); its pose estimate, its scans and its map follow the
solved graph. Without, the map is built in the odometry frame, as a robot without SLAM builds
it. The scores compare it with the truth in the world frame.

**Collisions.** A true pose *collides* when the robot's disc (``robot_radius``) overlaps a
truth-occupied cell of the world raster; every true pose along a step (every 2 cm) is checked and
counted (:attr:`ExploreRun.collisions`). The planner keeps the robot's centre on decision cells
whose centre lies more than ``robot_radius + inflation`` from every occupied cell's centre
(``inflation`` defaults to half a decision cell: an occupied cell's centre lies up to half a
cell inside the obstacle's face). Before each step a local check, on the robot's latest scan (its
own frame, as a local planner would use its laser), stops a step that would bring a seen
obstacle within ``robot_radius + clearance`` of the robot; the step is then *blocked* and the robot
decides again (:attr:`ExploreRun.blocked`). Neither check uses the truth to steer.
"""

from __future__ import annotations

import copy
import functools
import importlib.util
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import ndimage

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.core.geometry import compose, inverse, wrap_angle
from gpom.core.scan import Scan, SensorModel
from gpom.core.window import LocalWindow
from gpom.errors import GpomError, InputError
from gpom.explore.frontiers import frontiers
from gpom.explore.gain import variance_floor
from gpom.explore.planning import NextBestView, next_best_view
from gpom.explore.raster import MapRaster, as_raster
from gpom.explore.slam import ScanGraph
from gpom.poses import chain_conditional_covariances, first_visit_anchors
from gpom.sim.laser import simulate_scans
from gpom.sim.worlds import World

__all__ = [
    "GRID_THRESHOLDS",
    "POLICIES",
    "Decision",
    "ExploreConfig",
    "ExploreRun",
    "IncrementalGrid",
    "Policy",
    "collides",
    "explore",
    "first_fit",
    "gp_model",
    "grow_map",
    "load_world",
    "loop_closure_available",
    "odometry_covariance",
    "start_pose",
]

log = logging.getLogger(__name__)

#: The log-odds grid's free / occupied thresholds: a cell a beam passed once (p = 0.40) is free,
#: a cell hit once (p = 0.70) occupied (``docs/explore.md``).
GRID_THRESHOLDS = (0.45, 0.55)

#: Metres of the budget below which it is spent (a step is at least this long: shorter, it is
#: not taken).
BUDGET_TOLERANCE = 1e-6

#: With ``loop_closure``, a loop is looked for every this many scans (each look matches the new
#: scan to its nearest candidate): a revisited corridor closes a loop every few metres, not at
#: every step.
LOOP_EVERY = 5

#: A loop moves a scan in the map when its solved pose differs from the one the map has by more
#: than this [m, rad], or its told covariance's standard deviations by more (what moves its
#: points by less than about a centimetre at the laser's range is left as it was).
REPOSE_TOLERANCE = (0.01, 0.002)


@dataclass(frozen=True)
class Policy:
    """Which map a policy decides on and how it scores candidates.

    Attributes
    ----------
    name : its label.
    map_kind : ``"gp"`` (the GP map) or ``"grid"`` (the log-odds grid).
    gain : ``"variance"``, ``"mi"``, ``"entropy"``, ``"frontier_size"`` (explore_lite) or
        ``"random"`` (a reachable frontier drawn at random).
    utility : :func:`~gpom.explore.planning.next_best_view`'s ``utility``.
    lambda_ : its cost weight (``"exponential"``: per metre).
    samples : whether free cells are drawn as candidates besides the frontier goals.
    gain_kwargs : more arguments of the gain (``noise_variance``, ...).
    """

    name: str
    map_kind: str
    gain: str
    utility: str = "exponential"
    lambda_: float = 0.15
    samples: bool = True
    gain_kwargs: dict = field(default_factory=dict)


POLICIES: dict[str, Policy] = {
    "gp-variance": Policy(
        "gp-variance", "gp", "variance", gain_kwargs={"noise_variance": 1.0, "floor": "free"}
    ),
    "gp-mi": Policy("gp-mi", "gp", "mi"),
    "grid-frontier": Policy("grid-frontier", "grid", "frontier_size", "explore_lite", 0.0, False),
    "grid-mi": Policy("grid-mi", "grid", "mi"),
    "random-frontier": Policy("random-frontier", "grid", "random", "difference", 0.0, False),
}
"""The policies by name: the GP explorers and the grid baselines (one setting for every world;
``docs/explore.md`` has the table)."""


@dataclass(frozen=True)
class ExploreConfig:
    """The simulated robot, its sensor and the explorer's settings.

    Attributes
    ----------
    budget_m : metres the robot may drive.
    step_m : metres between scans.
    n_beams, fov, max_range, range_std : the laser (``fov`` [rad], full circle by default).
    odometry_noise : ``(trans [m / sqrt m], rot [rad / sqrt m])`` (module docstring).
    pose_covariance : the covariance a scan is told its odometry pose has: ``"relative"``, given
        the pose of the first scan within ``anchor_radius`` [m] of it (the drift since the robot
        was last where it is first seen, :func:`gpom.poses.chain_conditional_covariances`; as
        ``gpom map --pose-covariance relative``), or ``"marginal"``, the whole dead-reckoned
        covariance (grows with the path: after 100 m about a metre at the default noise, and
        the GP map blurs to unsure everywhere on a large floor plan).
    robot_radius : the robot's disc [m].
    inflation : extra clearance the planner keeps from occupied cells' centres [m] (None: half
        a decision cell).
    clearance : margin beyond ``robot_radius`` the local check keeps between the robot and the
        latest scan's hits [m]: it covers a step's motion noise (3 standard deviations across,
        0.02 m for a 0.5 m step at the default noise) and an obstacle's edge between two
        beams.
    resolution : cell size of the decision raster [m] (also the scores', :mod:`.metrics`).
    replan_every : steps after which the robot decides again even on its way.
    n_initial : scans on the spot before the first decision (the GP map's ``fit``).
    min_gain : when the best candidate's gain is below this share of the first decision's, the
        robot drives to the nearest reachable frontier instead (policies with gains in their
        own units: not ``frontier_size``, ``random``).
    n_samples : free cells drawn as candidates besides the frontier goals (policies with
        ``samples``).
    min_frontier_size : frontier clusters of fewer cells are no candidates.
    frontier_gap : frontier cells at most this many cells apart are one frontier (a real map's
        speckle breaks frontiers up; :func:`~gpom.explore.frontiers.frontiers`' ``gap``).
    frontier_width : on the GP map, only unknown regions at least this many decision cells
        wide make frontiers (``min_width``: not the unsure band the GP map keeps along every
        wall; on the grid every unknown cell counts, a cell no beam has crossed).
    unobserved_variance : on the GP map, cells whose latent variance exceeds this many times
        the variance floor (:func:`~gpom.explore.gain.variance_floor`, the median of the free
        cells') are unknown for the frontiers whatever their class (``unknown_variance``: the
        GP's mean reaches into space no beam has seen; on the floor plans a seen cell's
        variance stays under 3 floors, 99 % of them).
    snap_distance : a goal the robot cannot reach moves to the nearest reachable cell within
        this many metres through free space (None: the planner's radius plus two cells).
    blacklist_radius : goals within this many metres of a goal that failed (no step possible,
        no headway in ``max_tries`` decisions) or that the robot reached are not chosen again.
    max_tries : decisions in a row towards one goal without getting ``step_m`` closer before
        it is excluded.
    gain_beams : beams of the scan the gains assume (None: ``n_beams // 2``).
    gp : :class:`~gpom.core.mapper.GPOccupancyMap` settings over :func:`gp_model`'s.
    max_steps : a hard cap on steps (None: from the budget).
    refit_share : the GP map's tiles are refitted for a decision once the observations added
        near them pass this share of those they were fitted on (0: at every change;
        :attr:`gpom.core.map_state.MapState.tolerance`, as ``gpom replay --refit-share``). The
        scores (:mod:`.metrics`) map the scans with every tile refitted.
    refit_growth : the GP map is fitted again on every scan so far (hyperparameters and PLSC
        learnt again, :meth:`~gpom.core.mapper.GPOccupancyMap.fit`) once their number reaches this
        many times the number of its last fit (:func:`grow_map`; None: never, the first fit's
        are kept); the scores map the scans the same way.
    loop_closure : keep a pose graph of the odometry and of the loops closed by matching each
        new scan to the earlier scans near it (:class:`~gpom.explore.slam.ScanGraph`): when a
        loop closes, the graph is solved, the robot's pose estimate and the scans' poses and
        covariances follow it, and the map follows them (the GP map by
        :meth:`~gpom.core.mapper.GPOccupancyMap.repose`: only the tiles whose data moved are
        refitted; the grid made again). The graph is solved by GTSAM (``gpom[slam]``): None
        (the default) closes loops when GTSAM is installed and says once that it does not
        otherwise; True requires it; False: the map stays in the odometry frame.
    loop_radius, loop_gap : a loop candidate lies within ``loop_radius`` metres of the new
        scan (plus three standard deviations of its position) and at least
        ``loop_gap`` scans back (:class:`~gpom.explore.slam.ScanGraph`).
    warm_tiles : while a new fit's decision map is made ready, this many of its tiles with data
        a scan (:meth:`gpom.core.window.LocalWindow.prepare`), the previous map (updated with every
        scan) serves the decisions, as a robot would keep planning on the old map while a new
        one is fitted beside it. The new map serves once a decision on it would predict at most
        this many tiles more than one on the old map, or at the latest after its tiles to warm
        divided by this many scans; a fit that comes due meanwhile waits;
        None or 0: the new map serves at once, and the first decision after a fit predicts
        every tile.
    """

    budget_m: float = 120.0
    step_m: float = 0.5
    n_beams: int = 90
    fov: float = 2.0 * np.pi
    max_range: float = 6.0
    range_std: float = 0.02
    odometry_noise: tuple[float, float] = (0.01, 0.002)
    pose_covariance: str = "relative"
    anchor_radius: float = 5.0
    robot_radius: float = 0.2
    inflation: float | None = None
    clearance: float = 0.05
    resolution: float = 0.2
    replan_every: int = 10
    n_initial: int = 4
    min_gain: float = 0.02
    n_samples: int = 20
    min_frontier_size: int = 3
    frontier_gap: int = 1
    frontier_width: int = 3
    unobserved_variance: float = 4.0
    snap_distance: float | None = 1.0
    blacklist_radius: float = 0.5
    max_tries: int = 3
    gain_beams: int | None = None
    gp: dict = field(default_factory=dict)
    max_steps: int | None = None
    refit_share: float = 0.5
    refit_growth: float | None = 1.5
    warm_tiles: int | None = 8
    loop_closure: bool | None = None
    loop_radius: float = 2.0
    loop_gap: int = 20

    def sensor(self) -> SensorModel:
        return SensorModel(range_std=self.range_std, max_range=self.max_range, name="sim")


@dataclass
class Decision:
    """One decision: where the robot was, what it chose and what it cost.

    ``raster`` is the decision raster (with the GP's variance); ``nbv`` the
    :class:`~gpom.explore.planning.NextBestView` (None for a random frontier); ``goal`` ``[3]``
    or None when nothing was left; ``path_xy`` ``[K, 2]`` the cell centres to drive through;
    ``fitted_scans`` the scans of the last fit of the GP map it was made on (None: the grid);
    ``fallback`` whether the goal is the nearest reachable frontier (the policy's gains fell
    below ``min_gain``)."""

    step: int
    metres: float
    pose: np.ndarray
    goal: np.ndarray | None
    gain: float
    utility: float
    n_candidates: int
    seconds: float
    map_seconds: float
    raster: MapRaster | None = None
    nbv: NextBestView | None = None
    path_xy: np.ndarray | None = None
    fitted_scans: int | None = None
    fallback: bool = False

    def record(self) -> dict:
        return {
            "step": self.step,
            "metres": round(self.metres, 3),
            "pose": [round(float(v), 3) for v in self.pose],
            "goal": None if self.goal is None else [round(float(v), 3) for v in self.goal],
            "gain": float(self.gain) if np.isfinite(self.gain) else None,
            "utility": float(self.utility) if np.isfinite(self.utility) else None,
            "candidates": self.n_candidates,
            "seconds": round(self.seconds, 4),
            "map_seconds": round(self.map_seconds, 4),
            "fitted_scans": self.fitted_scans,
            "fallback": self.fallback,
        }


@dataclass
class ExploreRun:
    """What one closed-loop run did.

    Attributes
    ----------
    world : the world's name; ``bounds`` its extent ``(x0, y0, x1, y1)``.
    policy, config, seed : what drove it.
    true_poses, odom_poses : ``[N, 3]``, the pose of every scan: true, and the robot's estimate
        at the end of the run (the odometry, moved by the loops closed; without
        ``loop_closure`` the odometry itself).
    metres : ``[N]`` metres driven (true) when each scan was taken; ``seconds`` ``[N]`` wall
        seconds since the start; ``update_seconds`` ``[N]`` the map update after each scan.
    scans : the ``N`` scans, told the estimated poses and their covariances (as the map has
        them at the end).
    decisions : every :class:`Decision` (rasters dropped unless ``keep_rasters``).
    collisions : true poses whose disc overlapped the truth (checked every 2 cm);
        ``collision_points`` ``[C, 2]`` where.
    blocked : steps the local check on the latest scan stopped.
    stop : why it stopped: ``"budget"`` (the metres are driven), ``"explored"`` (no frontier
        left), ``"unreachable"`` (frontiers left, none of them reachable, or each one left
        already reached or given up), ``"stuck"`` (no step possible in ten decisions in a
        row), ``"max-steps"``.
    excluded : ``[K, 2]`` the goals excluded at the end (given up, or reached).
    recoveries : times no frontier was reachable and the cells that blocked steps and the
        goals given up were forgotten, to try again.
    loops : the loops closed (``loop_closure``): per loop, the scan (``scan``) matched to an
        earlier one (``to``), the match's ``inliers`` and ``rmse`` [m], and how far the solved
        graph moved the new scan's pose (``correction`` [m]) and the scans' at most
        (``largest`` [m]).
    graph : the pose graph (:class:`~gpom.explore.slam.ScanGraph`; None without
        ``loop_closure``): its odometry increments, loop edges and final estimates.
    model : the final map (``GPOccupancyMap`` or :class:`IncrementalGrid`).
    """

    world: str
    bounds: tuple[float, float, float, float]
    policy: Policy
    config: ExploreConfig
    seed: int
    true_poses: np.ndarray
    odom_poses: np.ndarray
    metres: np.ndarray
    seconds: np.ndarray
    update_seconds: np.ndarray
    scans: list[Scan]
    decisions: list[Decision]
    collisions: int
    collision_points: np.ndarray
    blocked: int
    stop: str
    model: object = None
    excluded: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    recoveries: int = 0
    loops: list[dict] = field(default_factory=list)
    graph: ScanGraph | None = None

    @property
    def distance(self) -> float:
        """Metres driven."""
        return float(self.metres[-1]) if len(self.metres) else 0.0

    def summary(self) -> dict:
        ds = np.array([d.seconds for d in self.decisions]) if self.decisions else np.zeros(1)
        us = self.update_seconds[self.config.n_initial :]
        return {
            "world": self.world,
            "policy": self.policy.name,
            "seed": self.seed,
            "metres": round(self.distance, 3),
            "scans": len(self.scans),
            "decisions": len(self.decisions),
            "collisions": int(self.collisions),
            "blocked": int(self.blocked),
            "stop": self.stop,
            "excluded_goals": len(self.excluded),
            "recoveries": int(self.recoveries),
            "loop_closure": self.graph is not None,
            "loops": len(self.loops),
            "seconds": round(float(self.seconds[-1]) if len(self.seconds) else 0.0, 3),
            "decision_seconds_median": round(float(np.median(ds)), 4),
            "decision_seconds_max": round(float(np.max(ds)), 4),
            "update_seconds_median": round(float(np.median(us)) if us.size else 0.0, 5),
            "update_seconds_max": round(float(np.max(us)) if us.size else 0.0, 5),
            "fit_seconds": round(float(self.update_seconds[: self.config.n_initial].sum()), 4),
        }


# ---------------------------------------------------------------------------- worlds
@functools.cache
def loop_closure_available() -> bool:
    """Whether the explorer can close loops (GTSAM installed); says so once when it cannot."""
    if importlib.util.find_spec("gtsam") is not None:
        return True
    log.warning(
        "exploring without loop closure: GTSAM is not installed (pip install 'gpom[slam]'); "
        "the map stays in the odometry frame"
    )
    return False


def odometry_covariance(
    cov: np.ndarray, distance: float, heading: float, noise: tuple[float, float]
) -> np.ndarray:
    """The odometry pose's covariance after driving ``distance`` metres along ``heading``.

    The error of the odometry pose (true minus odometry) after a step, linearised: the position
    error grows by the heading error times the step, ``[-sin, cos] * distance * e_theta``, plus
    the step's noise, ``N(0, trans^2 distance)`` along and across the heading; the heading error
    by ``N(0, rot^2 distance)`` (``noise = (trans, rot)``, the module docstring's motion model).
    ``distance`` 0 is a turn on the spot: the heading variance grows by ``(rot / 10)^2``.

    Returns ``F cov F^T + Q`` ``[3, 3]``.
    """
    trans, rot = float(noise[0]), float(noise[1])
    cov = np.asarray(cov, dtype=float)
    if distance <= 0.0:
        return cov + np.diag([0.0, 0.0, (0.1 * rot) ** 2])
    c, s = np.cos(heading), np.sin(heading)
    jac = np.array([[1.0, 0.0, -distance * s], [0.0, 1.0, distance * c], [0.0, 0.0, 1.0]])
    q = np.zeros((3, 3))
    q[:2, :2] = trans**2 * distance * np.eye(2)  # isotropic: along and across alike
    q[2, 2] = rot**2 * distance
    return jac @ cov @ jac.T + q


def start_pose(world: World) -> np.ndarray:
    """Where a robot starts in ``world``: the middle of ``regions["start"]`` (floor plans), else
    the first point of its first path, else (a map file) the cell nearest the middle of those
    at least 0.5 m from every obstacle (or half the largest clearance, if less) in the largest
    connected area of them, so that a real map's speckle or a closet does not hold the start;
    heading 0."""
    if "start" in world.regions:
        s = world.regions["start"]
        return np.array([0.5 * (s[0] + s[2]), 0.5 * (s[1] + s[3]), 0.0])
    if world.paths:
        p = next(iter(world.paths.values()))
        return np.array([p[0, 0], p[0, 1], 0.0])
    ny, nx = world.shape
    free = ~world.occupied
    clear = ndimage.distance_transform_edt(free) * world.resolution
    if clear.max() > 0:
        roomy = clear >= min(0.5, 0.5 * float(clear.max()))
        labels, n = ndimage.label(roomy)
        if n:
            free = labels == 1 + int(np.argmax(np.bincount(labels.ravel())[1:]))
    _, (ir, ic) = ndimage.distance_transform_edt(~free, return_indices=True)
    r, c = int(ir[ny // 2, nx // 2]), int(ic[ny // 2, nx // 2])
    return np.array(
        [
            world.origin[0] + (c + 0.5) * world.resolution,
            world.origin[1] + (r + 0.5) * world.resolution,
            0.0,
        ]
    )


def load_world(spec: str, seed: int = 0, size: tuple[float, float] = (20.0, 15.0)) -> World:
    """A world by name: ``floorplan[:SEED[:WxH]]`` (a ``size`` or ``W`` m x ``H`` m floor plan,
    0.05 m), ``two-platform``, ``street``, or the path of a map_server YAML (its occupied and
    unknown pixels are the truth's obstacles; free pixels are free)."""
    from gpom.sim.floorplans import floor_plan
    from gpom.sim.streets import street
    from gpom.sim.worlds import two_platform

    name, _, arg = spec.partition(":")
    if name in ("floorplan", "floor-plan", "floor_plan"):
        arg, _, dims = arg.partition(":")
        try:
            s = int(arg) if arg else seed
            if dims:
                size = tuple(float(v) for v in dims.lower().split("x"))
        except ValueError:
            size = ()
        if len(size) != 2 or not all(np.isfinite(v) and v > 0 for v in size):
            raise InputError(
                f"world: expected floorplan[:SEED[:WxH]] (e.g. floorplan:7:40x30), got {spec!r}"
            )
        w = floor_plan(s, size=size, resolution=0.05)
        w.name = f"floorplan:{s}" if not dims else f"floorplan:{s}:{size[0]:g}x{size[1]:g}"
        return w
    if name in ("two-platform", "two_platform"):
        return two_platform(int(arg) if arg else seed, resolution=0.05)
    if name == "street":
        return street(int(arg) if arg else seed, resolution=0.05)
    path = Path(spec)
    if path.suffix.lower() in (".yaml", ".yml"):
        from gpom.io.map_server import read_map_server

        m = read_map_server(path)
        if abs(m.origin[2]) > 1e-9:
            raise InputError(f"{path}: a rotated map origin (yaw {m.origin[2]}) is not supported")
        return World(m.data != 0, (m.origin[0], m.origin[1]), m.resolution, name=path.stem)
    raise InputError(
        f"world: expected floorplan[:SEED], two-platform, street or a map YAML, got {spec!r}"
    )


def collides(world: World, points: np.ndarray, radius: float) -> np.ndarray:
    """Whether a disc of ``radius`` at each of ``points [N, 2]`` overlaps a truth-occupied cell
    of ``world`` (the distance from the centre to the cell's square is below the radius)."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    res = world.resolution
    k = int(np.ceil(radius / res)) + 1
    d = np.arange(-k, k + 1)
    iy, ix, _ = world.cell_index(pts)
    # the cells within k of each point's cell
    rows = iy[:, None, None] + d[None, :, None]
    cols = ix[:, None, None] + d[None, None, :]
    ny, nx = world.shape
    inside = (rows >= 0) & (rows < ny) & (cols >= 0) & (cols < nx)
    occ = np.where(
        inside, world.occupied[np.clip(rows, 0, ny - 1), np.clip(cols, 0, nx - 1)], False
    )
    x0 = world.origin[0] + cols * res
    y0 = world.origin[1] + rows * res
    dx = np.maximum(np.maximum(x0 - pts[:, 0, None, None], 0), pts[:, 0, None, None] - (x0 + res))
    dy = np.maximum(np.maximum(y0 - pts[:, 1, None, None], 0), pts[:, 1, None, None] - (y0 + res))
    near = dx * dx + dy * dy < radius * radius
    return np.any(occ & near, axis=(1, 2))


# ---------------------------------------------------------------------------- maps
class IncrementalGrid:
    """The log-odds grid (:class:`~gpom.baselines.log_odds.OccupancyGridMap`'s update rule) over
    fixed ``bounds``, one scan at a time: the same log-odds as one ``fit`` on all the scans (each
    scan's update is ``l_free`` / ``l_occ`` per touched cell, clamped after each scan)."""

    def __init__(self, bounds, resolution: float, **grid_params) -> None:
        self.bounds = tuple(float(b) for b in bounds)
        self.resolution = float(resolution)
        self.params = grid_params
        self._template = OccupancyGridMap(resolution=resolution, **grid_params)
        self.log_odds_ = None
        self.n_scans_ = 0

    def update(self, scans) -> IncrementalGrid:
        g = self._template
        for scan in scans:
            one = OccupancyGridMap(resolution=self.resolution, **self.params).fit(
                [scan], bounds=self.bounds
            )
            if self.log_odds_ is None:
                self.log_odds_ = np.zeros_like(one.log_odds_)
                self.origin_ = one.origin_
            self.log_odds_ = np.clip(self.log_odds_ + one.log_odds_, g.l_min, g.l_max)
            self.n_scans_ += 1
        return self

    fit = update

    def probability(self) -> np.ndarray:
        return 0.5 * (1.0 + np.tanh(0.5 * self.log_odds_))

    def raster(self, thresholds=GRID_THRESHOLDS) -> MapRaster:
        return MapRaster(self.probability(), self.origin_, self.resolution, None, thresholds)


def gp_model(random_state: int = 0, **overrides):
    """The :class:`~gpom.core.mapper.GPOccupancyMap` the explorer and the scores use: defaults, free
    points merged on 0.2 m cells (``free_merge_resolution``, ``docs/growth.md``: a whole-map
    query after a few scans costs a third of the default's on a floor plan, at about the same
    share classified correctly), a tile cache holding every tile of a small world (a whole-map
    query refits only the tiles the last scans touched) and one process."""
    from gpom.core.mapper import GPOccupancyMap

    params = dict(random_state=random_state, free_merge_resolution=0.2, tile_cache=4096, n_jobs=1)
    params.update(overrides)
    return GPOccupancyMap(**params)


def grow_map(
    model, scans: list[Scan], done: int, upto: int, fitted_at: int, growth: float | None
) -> int:
    """Add ``scans[done:upto]`` to ``model`` (last fitted on the first ``fitted_at`` scans) as
    the explorer does: by :meth:`~gpom.core.mapper.GPOccupancyMap.update`, and by a whole
    :meth:`~gpom.core.mapper.GPOccupancyMap.fit` on every scan so far once their number reaches
    ``growth`` times ``fitted_at``: with ``growth`` 2 a map of 4 scans is fitted again at 8,
    16, 32, ... scans, so the hyperparameters and the PLSC follow the world as it is seen, at a
    cost that grows linearly with the scans (None: updates only). Returns the number of scans
    of the last fit."""
    while done < upto:
        if growth is not None:
            at = max(done + 1, math.ceil(float(growth) * fitted_at - 1e-9))
            if at <= upto:
                if at - 1 > done:
                    model.update(scans[done : at - 1])
                model.fit(scans[:at])
                done = fitted_at = at
                continue
        model.update(scans[done:upto])
        done = upto
    return fitted_at


def first_fit(scans: list[Scan], n_initial: int) -> int | None:
    """The scans of the map's first fit: the first ``n_initial``, or more until one of them has
    a hit (:meth:`~gpom.core.scan.Scan.hit_mask`: the GP map needs hits and free space); None while
    none has."""
    for k, scan in enumerate(scans):
        if scan.hit_mask().any():
            return max(int(n_initial), k + 1)
    return None


def _decision_raster(model, window, bounds, blockers) -> MapRaster:
    """The map a decision is made on: the GP map's ``window`` over ``bounds``
    (:meth:`gpom.core.window.LocalWindow.region`: only tiles refitted since the last decision are
    predicted again), or the grid; cells where the robot was blocked set occupied."""
    raster = model.raster() if window is None else as_raster(window.region(bounds))
    if not blockers:
        return raster
    pts = np.concatenate(blockers)
    r, c, inside = raster.cell_of(pts)
    p = raster.probability.copy()
    p[r[inside], c[inside]] = 1.0
    return replace(raster, probability=p)


# ---------------------------------------------------------------------------- the loop
def _hits_robot_frame(scan: Scan) -> np.ndarray:
    r = scan.ranges
    ok = np.isfinite(r) & (r < scan.sensor.max_range)
    a = scan.bearings[ok] + scan.sensor.mount[2]
    return np.column_stack(
        [scan.sensor.mount[0] + r[ok] * np.cos(a), scan.sensor.mount[1] + r[ok] * np.sin(a)]
    )


#: Sideways offsets [m] of a blocked step tried before it counts as blocked (a passage a few
#: centimetres off the planned cell centres: on real floor plans, gaps the robot fits through
#: with little to spare).
_NUDGES = (0.05, -0.05, 0.1, -0.1, 0.15, -0.15)


def _escapes(hits: np.ndarray, odom_poses: list, here: np.ndarray, co: float, si: float):
    """Moves [m, world frame] a boxed-in robot tries: back to the previous scan's pose, then
    0.1 and 0.2 m straight away from the nearest hit and 45 degrees either side of that."""
    if len(odom_poses) > 1:
        back = np.asarray(odom_poses[-2][:2], dtype=float) - here
        if float(np.hypot(*back)) > 1e-6:
            yield back
    if hits.size == 0:
        return
    h = hits[int(np.argmin((hits**2).sum(-1)))]
    away = -np.array([co * h[0] - si * h[1], si * h[0] + co * h[1]])
    away /= max(float(np.hypot(*away)), 1e-9)
    for dist in (0.1, 0.2):
        for turn in (0.0, np.pi / 4, -np.pi / 4):
            c, s = np.cos(turn), np.sin(turn)
            yield dist * np.array([c * away[0] - s * away[1], s * away[0] + c * away[1]])


def _blocked(hits: np.ndarray, target: np.ndarray, radius: float) -> np.ndarray | None:
    """The hits (indices) that driving from the origin to ``target`` (robot frame) would bring
    within ``radius`` (closer than they are now), None if none."""
    if hits.size == 0:
        return None
    d = float(np.hypot(*target))
    n = max(2, int(np.ceil(d / 0.05)) + 1)
    t = np.linspace(0.0, 1.0, n)[1:, None]
    pts = t * target[None, :]
    d2 = ((pts[:, None, :] - hits[None, :, :]) ** 2).sum(-1)
    now = (hits**2).sum(-1)  # hits already that close do not block moving away from them
    close = np.any((d2 < radius * radius) & (d2 < now[None, :] - 1e-12), axis=0)
    return np.flatnonzero(close) if close.any() else None


def _track_cells(
    raster: MapRaster, points: list[np.ndarray], blockers: list[np.ndarray], radius: float
) -> np.ndarray:
    """``bool [ny, nx]``: the raster cells of the robot's track (``points``, each ``[K, 2]``,
    sampled every quarter cell along its path), with a side cell added at every diagonal step
    so that the planner, which cuts no corners, can follow it; less the cells within ``radius``
    of what blocked a step (``blockers``): where the local check stopped the robot, the way is
    not open after all."""
    mask = np.zeros(raster.shape, dtype=bool)
    if not points:
        return mask
    r, c, inside = raster.cell_of(np.concatenate(points))
    r, c = r[inside], c[inside]
    mask[r, c] = True
    diag = (r[1:] != r[:-1]) & (c[1:] != c[:-1])
    mask[r[:-1][diag], c[1:][diag]] = True
    if blockers:
        br, bc, bin_ = raster.cell_of(np.concatenate(blockers))
        hit = np.zeros(raster.shape, dtype=bool)
        hit[br[bin_], bc[bin_]] = True
        clear = ndimage.distance_transform_edt(~hit) * raster.resolution
        mask &= clear > radius
    return mask


def _along(a: np.ndarray, b: np.ndarray, resolution: float) -> np.ndarray:
    """Points every quarter cell from ``a`` to ``b`` (both ``[2]``), ``b`` included."""
    n = max(1, int(np.ceil(float(np.hypot(*(b - a))) / (0.25 * resolution))))
    return a[None, :] + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a)[None, :]


def explore(
    world: World,
    policy: str | Policy = "gp-variance",
    config: ExploreConfig | None = None,
    *,
    start: np.ndarray | None = None,
    seed: int = 0,
    callback: Callable[[Decision, ExploreRun], None] | None = None,
    keep_rasters: bool = False,
    **overrides,
) -> ExploreRun:
    """Explore ``world`` in closed loop (module docstring).

    Parameters
    ----------
    world : the truth.
    policy : a :class:`Policy` or a name in :data:`POLICIES`.
    config : :class:`ExploreConfig`; ``overrides`` replace its fields.
    start : ``(x, y, theta)`` (default :func:`start_pose`); it must not collide.
    seed : seeds the sensor and odometry noise, the random candidates and the GP.
    callback : ``callback(decision, run)`` after every decision (the run so far); the decision
        holds its raster.
    keep_rasters : keep every decision's raster in ``run.decisions``.

    Returns
    -------
    :class:`ExploreRun`.
    """
    cfg = replace(config or ExploreConfig(), **overrides)
    if isinstance(policy, str) and policy not in POLICIES:
        raise InputError(f"policy: expected one of {', '.join(POLICIES)}, got {policy!r}")
    pol = POLICIES[policy] if isinstance(policy, str) else policy
    if pol.map_kind not in ("gp", "grid"):
        raise InputError(f"policy.map_kind: expected 'gp' or 'grid', got {pol.map_kind!r}")
    if not (cfg.budget_m > 0 and cfg.step_m > 0 and cfg.robot_radius >= 0):
        raise InputError("budget_m and step_m must be > 0, robot_radius >= 0")
    pose0 = start_pose(world) if start is None else np.asarray(start, dtype=float).ravel()
    if pose0.size == 2:
        pose0 = np.array([pose0[0], pose0[1], 0.0])
    if pose0.size != 3 or not np.all(np.isfinite(pose0)):
        raise InputError(f"start: expected x,y[,theta], got {start}")
    if collides(world, pose0[None, :2], cfg.robot_radius)[0]:
        raise InputError(
            f"start: the robot (radius {cfg.robot_radius} m) at {pose0[:2]} hits an obstacle"
        )
    bounds = world.extent
    res = float(cfg.resolution)
    radius = cfg.robot_radius + (0.5 * res if cfg.inflation is None else float(cfg.inflation))
    gain_beams = cfg.gain_beams or max(8, cfg.n_beams // 2)
    sensor = cfg.sensor()
    rng = np.random.default_rng([seed, 1])
    noise_rng = np.random.default_rng([seed, 2])
    trans_std, rot_std = (float(v) for v in cfg.odometry_noise)

    if cfg.pose_covariance not in ("relative", "marginal"):
        raise InputError(
            f"pose_covariance: expected relative or marginal, got {cfg.pose_covariance!r}"
        )
    true_pose, odom_pose = pose0.copy(), pose0.copy()
    odom_cov = np.zeros((3, 3))
    marginal_covs: list[np.ndarray] = []  # each scan's dead-reckoned covariance
    true_poses, odom_poses, metres, seconds, upd_s = [], [], [], [], []
    scans: list[Scan] = []
    decisions: list[Decision] = []
    collision_pts: list[np.ndarray] = []
    blockers: list[np.ndarray] = []
    blocked = 0
    driven = 0.0
    t0 = time.perf_counter()
    model = (
        gp_model(random_state=seed, **cfg.gp)
        if pol.map_kind == "gp"
        else IncrementalGrid(bounds, res)
    )
    fitted_at = 0  # scans in the map's last fit (0: not fitted yet)
    growth = cfg.refit_growth if pol.map_kind == "gp" else None
    window = None  # the GP map's decision window (LocalWindow), once the loop starts
    early = IncrementalGrid(bounds, res) if pol.map_kind == "gp" else None  # until it is fitted
    serving = None  # while a new fit's window warms: the previous map, serving decisions
    warming = None  # ... and the new map's window, made ready warm_tiles a scan
    turns = 0  # ... and the scans its warm-up may still take
    closing = loop_closure_available() if cfg.loop_closure is None else bool(cfg.loop_closure)
    if closing and not loop_closure_available():
        raise GpomError("loop_closure: the pose graph is solved by GTSAM: pip install gpom[slam]")
    graph = ScanGraph(pose0, radius=cfg.loop_radius, min_gap=cfg.loop_gap) if closing else None
    own_hits: list[np.ndarray] = []  # each scan's hits in its own frame (loop matching)
    loops: list[dict] = []
    last_look = -LOOP_EVERY

    def fitted_on(n: int) -> None:
        nonlocal fitted_at
        fitted_at = n
        if pol.map_kind == "gp":  # a new fit: its tiles refit for decisions by refit_share
            model.state_.tolerance = float(cfg.refit_share)

    def grow_scan(scan: Scan) -> None:
        """Add the newest scan to the map (:func:`grow_map`); with ``warm_tiles``, a whole
        refit leaves the map as it was serving the decisions until the new one's window is
        ready."""
        nonlocal serving, warming, window, turns
        n = len(scans)
        due = growth is not None and n >= math.ceil(float(growth) * fitted_at - 1e-9)
        start = bool(due and window is not None and cfg.warm_tiles and serving is None)
        if start:
            serving = copy.copy(model)  # fit replaces the map's state: the copy keeps the old
            window.model = serving
        # while a new map warms, the next fit waits for it: fits a few scans apart would
        # restart the warm-up each time, and the first map would serve on and on
        wait = serving is not None and not start
        last = grow_map(model, scans, n - 1, n, fitted_at, None if wait else growth)
        if last != fitted_at:
            fitted_on(last)
        if serving is None:
            return
        serving.update([scan])
        k = int(cfg.warm_tiles)
        if warming is None:
            warming = LocalWindow(model, window.side, res, origin=bounds[:2])
            turns = -(-warming.prepare(bounds, 0) // k)  # a turn for each of its tiles
        # ready once a decision on it would predict no more tiles than one on the old map, less
        # those it warms a scan (while the robot explores, tiles change faster than they warm),
        # or once each tile it had to warm has had its turn: what is left then is the churn of
        # the new scans, which waiting longer does not shrink (a large world's never would)
        left = warming.prepare(bounds, k)
        turns -= 1
        if left <= window.prepare(bounds, 0) + k or turns <= 0:
            window, serving, warming = warming, None, None

    def fit_first() -> None:
        """Fit the map on the scans so far once it can be (:func:`first_fit`); until then the
        GP explorer decides on the log-odds grid of the same scans."""
        nonlocal window
        if pol.map_kind == "gp" and first_fit(scans, cfg.n_initial) is None:
            early.update(scans[early.n_scans_ :])
            return
        model.fit(scans)
        fitted_on(len(scans))
        if pol.map_kind == "gp":  # the decisions' map: tile predictions kept while their GP stands
            side = max(bounds[2] - bounds[0], bounds[3] - bounds[1])
            window = LocalWindow(model, side, res, origin=bounds[:2])

    def told_covariance() -> np.ndarray:
        """The covariance the next scan is told (``pose_covariance``): given its anchor's."""
        marginal_covs.append(odom_cov.copy())
        if cfg.pose_covariance == "marginal" or not odom_poses:
            return odom_cov.copy()
        if graph is not None and graph.loops_:  # the graph's, loops included
            seen = np.asarray(odom_poses, dtype=float)
            d = np.hypot(*(seen[:, :2] - odom_pose[:2]).T)
            near = np.flatnonzero(d <= float(cfg.anchor_radius))
            if near.size == 0:
                return np.zeros((3, 3))
            return graph.relative_covariance(int(near[0]), len(graph) - 1)
        seen = np.asarray(odom_poses, dtype=float)
        near = np.flatnonzero(
            np.hypot(*(seen[:, :2] - odom_pose[:2]).T) <= float(cfg.anchor_radius)
        )
        if near.size == 0:  # a place first seen: its own anchor
            return np.zeros((3, 3))
        a = int(near[0])
        pair = np.stack([seen[a], odom_pose])
        covs = np.stack([marginal_covs[a], odom_cov])
        return chain_conditional_covariances(pair, covs, np.array([0, 0]))[1]

    def odometry_vertex() -> None:
        """The new scan's vertex in the pose graph: the commanded increment since the last
        scan, with the motion model's covariance (module docstring)."""
        if graph is None or not odom_poses:
            return
        u = compose(inverse(odom_poses[-1]), odom_pose)
        d = float(np.hypot(u[0], u[1]))
        if d > 0.0:
            q = np.diag([trans_std**2 * d, trans_std**2 * d, rot_std**2 * d])
        else:
            q = np.diag([0.0, 0.0, (0.1 * rot_std) ** 2])
        graph.add_odometry(u, q)

    def close_loop() -> None:
        """Look for a loop at the newest scan; when one is kept, the poses, the scans and the
        map follow the solved graph (``loop_closure``)."""
        nonlocal odom_pose, odom_cov, model, early, track, last_look
        k = len(scans) - 1
        if graph is None or k - last_look < LOOP_EVERY:
            return
        candidates = graph.loop_candidates(k)
        if candidates.size == 0:
            return
        last_look = k
        j = int(candidates[0])
        match, kept, _ = graph.try_loop(k, j, own_hits)
        if not kept:
            return
        before = graph.poses_.copy()
        after = graph.add_loop(j, k, match)
        moved = np.hypot(*(after[:, :2] - before[:, :2]).T)
        loops.append(
            dict(
                scan=k,
                to=j,
                inliers=round(float(match.inliers), 3),
                rmse=round(float(match.rmse), 4),
                correction=round(float(moved[-1]), 4),
                largest=round(float(moved.max()), 4),
                metres=round(driven, 2),
            )
        )
        odom_pose = after[-1].copy()
        odom_poses[:] = [p.copy() for p in after]
        odom_cov = graph.covs_[-1].copy()
        marginal_covs[:] = [c.copy() for c in graph.covs_]
        if cfg.pose_covariance == "marginal":
            told = graph.covs_
        else:
            told = graph.conditional_covariances(first_visit_anchors(after, cfg.anchor_radius))
        tol_xy, tol_th = REPOSE_TOLERANCE
        changed = False
        for i, scan in enumerate(scans):
            dp = np.abs(after[i] - scan.pose)
            dp[2] = abs(float(wrap_angle(after[i, 2] - scan.pose[2])))
            old_sd = np.sqrt(np.clip(np.diag(scan.pose_cov), 0.0, None))
            new_sd = np.sqrt(np.clip(np.diag(told[i]), 0.0, None))
            dsd = np.abs(new_sd - old_sd)
            if max(dp[0], dp[1], dsd[0], dsd[1]) > tol_xy or max(dp[2], dsd[2]) > tol_th:
                scans[i] = replace(scan, pose=after[i].copy(), pose_cov=told[i].copy())
                changed = True
        track = [after[:1, :2].copy()] + [
            _along(after[i - 1, :2], after[i, :2], res) for i in range(1, len(after))
        ]
        if not changed:
            return
        if pol.map_kind == "grid":
            model = IncrementalGrid(bounds, res).update(scans)
        elif fitted_at:
            model.repose(scans)
            if serving is not None:
                serving.repose(scans)
        else:
            early = IncrementalGrid(bounds, res).update(scans)

    def take_scan() -> Scan:
        odometry_vertex()
        scan = simulate_scans(
            world,
            true_pose[None],
            sensor,
            cfg.n_beams,
            cfg.fov,
            rng=noise_rng,
            timestamps=np.array([float(len(scans))]),
        )[0]
        scan = Scan(
            pose=odom_pose.copy(),
            ranges=scan.ranges,
            bearings=scan.bearings,
            pose_cov=told_covariance(),
            sensor=sensor,
            timestamp=scan.timestamp,
        )
        scans.append(scan)
        true_poses.append(true_pose.copy())
        odom_poses.append(odom_pose.copy())
        own_hits.append(_hits_robot_frame(scan))
        metres.append(driven)
        ts = time.perf_counter()
        if fitted_at:
            grow_scan(scan)
        elif len(scans) >= cfg.n_initial:
            fit_first()
        close_loop()
        upd_s.append(time.perf_counter() - ts)
        seconds.append(time.perf_counter() - t0)
        return scan

    def run_so_far(stop: str) -> ExploreRun:
        return ExploreRun(
            world=world.name,
            bounds=bounds,
            policy=pol,
            config=cfg,
            seed=seed,
            true_poses=np.array(true_poses).reshape(-1, 3),
            odom_poses=np.array(odom_poses).reshape(-1, 3),
            metres=np.array(metres),
            seconds=np.array(seconds),
            update_seconds=np.array(upd_s),
            scans=list(scans),
            decisions=decisions,
            collisions=len(collision_pts),
            collision_points=np.array(collision_pts).reshape(-1, 2),
            blocked=blocked,
            stop=stop,
            model=model,
            excluded=np.array(reached + failed, dtype=float).reshape(-1, 2),
            recoveries=recoveries,
            loops=list(loops),
            graph=graph,
        )

    # the first scans, turning on the spot
    for k in range(max(1, cfg.n_initial)):
        if k:
            turn = 2.0 * np.pi / max(1, cfg.n_initial)
            odom_pose[2] = wrap_angle(odom_pose[2] + turn)
            true_pose[2] = wrap_angle(true_pose[2] + turn + noise_rng.normal(0.0, rot_std * 0.1))
            odom_cov = odometry_covariance(odom_cov, 0.0, odom_pose[2], cfg.odometry_noise)
        take_scan()
    if not fitted_at:
        fit_first()

    first_gain = None
    stop = "budget"
    max_steps = cfg.max_steps or int(np.ceil(cfg.budget_m / cfg.step_m * 3)) + 10
    steps = 0
    stuck = 0
    reached: list[np.ndarray] = []  # goals reached: not chosen again
    failed: list[np.ndarray] = []  # goals given up: not chosen again, unless cleared
    cleared_at = 0.0  # metres driven when the blocked cells and failed goals were last cleared
    cleared_xy = None  # where the robot was then (the pose estimate's frame)
    moved_on = True  # whether it has been two steps away from there since
    recoveries = 0
    track = [odom_pose[None, :2].copy()]  # where the robot's centre has been (estimate's frame)
    attempt = None  # [goal xy, its least path cost so far, decisions without headway]
    while True:
        # -- decide
        td = time.perf_counter()
        # before the GP map can be fitted, the grid of the same scans, and a gain it has
        unfitted = pol.map_kind == "gp" and not fitted_at
        raster = _decision_raster(early if unfitted else model, window, bounds, blockers)
        gain_name, gain_kwargs = pol.gain, pol.gain_kwargs
        if unfitted and pol.gain == "variance":
            gain_name, gain_kwargs = "entropy", {}
        if pol.gain == "random":
            gain_name = "frontier_size"
        # the robot's track is free, whatever the map makes of it (a GP map's door jambs can
        # spread over the doorway the robot came through), and stays open to the planner
        keep = _track_cells(raster, track, blockers, radius)
        if keep.any():
            prob = raster.probability.copy()
            prob[keep] = np.minimum(prob[keep], 0.5 * float(raster.thresholds[0]))
            raster = replace(raster, probability=prob)
        # on the GP map the frontiers that decide whether the run goes on leave out its unsure
        # band along walls and count unobserved cells unknown; its candidates keep every
        # frontier's goal (views next to what it is unsure of)
        unexplored = None
        if raster.variance is not None:
            unexplored = frontiers(
                raster,
                min_size=cfg.min_frontier_size,
                gap=cfg.frontier_gap,
                min_width=cfg.frontier_width,
                unknown_variance=cfg.unobserved_variance * variance_floor(raster),
            )
        map_s = time.perf_counter() - td
        nbv = next_best_view(
            raster,
            odom_pose,
            gain=gain_name,
            utility=pol.utility,
            lambda_=pol.lambda_,
            n_beams=gain_beams,
            max_range=cfg.max_range,
            fov=cfg.fov,
            robot_radius=radius,
            min_frontier_size=cfg.min_frontier_size,
            n_samples=cfg.n_samples if pol.samples else 0,
            seed=int(rng.integers(1 << 31)),
            snap_distance=cfg.snap_distance,
            gain_kwargs=gain_kwargs,
            min_distance=cfg.step_m,
            keep_open=keep,
            exclude=np.array(reached + failed).reshape(-1, 2),
            exclude_radius=cfg.blacklist_radius,
            exclude_sources=("frontier", "unexplored"),
            frontier_gap=cfg.frontier_gap if unexplored is None else 0,
            extra_frontiers=unexplored,
        )
        table = nbv.table
        n_cand = len(table.gain)
        reach = np.isfinite(table.utility)
        kind = "frontier" if unexplored is None else "unexplored"
        open_fronts = np.flatnonzero(reach & (table.source == kind))
        left = nbv.frontiers if unexplored is None else unexplored
        pick, fallback = nbv.index, False
        # a policy with gains of its own (not explore_lite's frontier size) goes on while they
        # are worth it, frontiers or none; below min_gain of the first decision's, they tell
        # no view apart, and the nearest reachable frontier is the goal
        worth = False
        if pol.gain not in ("frontier_size", "random") and not unfitted:
            best = float(np.max(np.where(reach, table.gain, 0))) if reach.any() else 0.0
            first = first_gain is None
            if first:
                first_gain = best
            worth = nbv.index >= 0 and (first or best >= cfg.min_gain * first_gain)
        stranded = bool(left) and open_fronts.size == 0 and not worth
        if stranded and (blockers or failed) and driven > cleared_at and moved_on:
            # frontiers left, none reachable: forget what blocked steps and the goals given up,
            # and try again (move_base's clear-costmap recovery); again only once the robot has
            # been two steps away from here (going back and forth a step at one spot, it would
            # clear and block the same cells until its budget is spent)
            blockers.clear()
            failed.clear()
            cleared_at, cleared_xy, moved_on, attempt = driven, odom_pose[:2].copy(), False, None
            recoveries += 1
            continue
        if open_fronts.size == 0 and not worth:
            # no frontier left, or none the robot can reach
            pick, stop = -1, "explored" if not left else "unreachable"
        elif pol.gain == "random":
            pick = int(open_fronts[int(rng.integers(open_fronts.size))])
        elif pol.gain != "frontier_size" and not unfitted and not worth:
            pick = int(open_fronts[np.argmin(table.cost[open_fronts])])
            fallback = True
        goal = path = None
        gain, util = 0.0, -np.inf
        if pick >= 0:
            goal = table.poses[pick].copy()
            path = nbv.path if pick == nbv.index else nbv.costs.path_to(tuple(table.cells[pick]))
            gain, util = float(table.gain[pick]), float(table.utility[pick])
        path_xy = None
        if path is not None:
            path_xy = raster.centre(path.cells[:, 0], path.cells[:, 1]).reshape(-1, 2)
        dec = Decision(
            step=len(scans) - 1,
            metres=driven,
            pose=odom_pose.copy(),
            goal=goal,
            gain=gain,
            utility=float(util),
            n_candidates=int(n_cand),
            seconds=time.perf_counter() - td,
            map_seconds=map_s,
            raster=raster,
            nbv=nbv,
            path_xy=path_xy,
            fitted_scans=None if window is None else int(window.model.updates_["fitted_scans"]),
            fallback=fallback,
        )
        decisions.append(dec)
        if callback is not None:
            callback(dec, run_so_far("running"))
        if not keep_rasters:
            dec.raster, dec.nbv = None, None
        if goal is None:
            break
        # a goal the robot keeps heading for without getting closer is given up
        cost = float(table.cost[pick])
        if attempt is not None and np.hypot(*(goal[:2] - attempt[0])) < cfg.blacklist_radius:
            if cost < attempt[1] - cfg.step_m:
                attempt[1], attempt[2] = cost, 0
            else:
                attempt[2] += 1
        else:
            attempt = [goal[:2].copy(), cost, 0]
        if attempt[2] >= cfg.max_tries:
            failed.append(goal[:2].copy())
            attempt = None
            continue
        # -- drive
        waypoints = list(path_xy[1:]) if len(path_xy) > 1 else [path_xy[0]]
        waypoints.append(np.asarray(goal[:2], dtype=float))
        moved_any = False
        k_steps = 0
        reason = None
        while waypoints and k_steps < cfg.replan_every:
            # the budget is spent to a micrometre: a step shorter than that is no step (and
            # would be tried again and again)
            if driven >= cfg.budget_m - BUDGET_TOLERANCE:
                reason = "budget"
                break
            if steps >= max_steps:
                reason = "max-steps"
                break
            # the point step_m ahead along the waypoints (or the last)
            room = min(cfg.step_m, cfg.budget_m - driven)
            here = odom_pose[:2].copy()
            target = here
            while waypoints:
                seg = waypoints[0] - target
                ls = float(np.hypot(*seg))
                if ls <= room + 1e-9:
                    # only straight runs: a turn ends the step at the corner
                    target = waypoints.pop(0)
                    room -= ls
                    if waypoints:
                        nxt = waypoints[0] - target
                        if np.hypot(*nxt) > 1e-9 and np.hypot(*seg) > 1e-9:
                            cos = np.dot(seg, nxt) / (np.hypot(*seg) * np.hypot(*nxt))
                            if cos < 0.999:
                                break
                else:
                    target = target + seg * (room / ls)
                    room = 0.0
                    break
                if room <= 1e-9:
                    break
            delta = target - here
            d = float(np.hypot(*delta))
            if d < BUDGET_TOLERANCE:
                # the next waypoint is here (popped: go on), or what is left of the budget
                # is no step
                if not waypoints or cfg.budget_m - driven < 2.0 * BUDGET_TOLERANCE:
                    break
                continue
            heading = float(np.arctan2(delta[1], delta[0]))
            co, si = np.cos(odom_pose[2]), np.sin(odom_pose[2])
            local = np.array([co * delta[0] + si * delta[1], -si * delta[0] + co * delta[1]])
            hits = _hits_robot_frame(scans[-1])
            near = _blocked(hits, local, cfg.robot_radius + cfg.clearance)
            if near is not None:  # a step a little to the side, as a local planner would
                side = np.array([-delta[1], delta[0]]) / d
                for off in _NUDGES:
                    moved = target + off * side - here
                    lm = np.array([co * moved[0] + si * moved[1], -si * moved[0] + co * moved[1]])
                    if _blocked(hits, lm, cfg.robot_radius + cfg.clearance) is None:
                        target, delta, near = target + off * side, moved, None
                        d = float(np.hypot(*delta))
                        heading = float(np.arctan2(delta[1], delta[0]))
                        break
            backing = False
            seen = None
            if near is not None:
                # boxed in: back up the way it came (a step it made a moment ago), or else
                # step away from the nearest hit, if that keeps the robot's disc off every
                # hit, and decide again from there; what blocked the step is remembered either
                # way (else the next plan takes the same step, and the robot goes back and
                # forth between two poses until its budget is spent)
                seen = hits[near]
                room = min(cfg.step_m, cfg.budget_m - driven)
                for moved in _escapes(hits, odom_poses, here, co, si):
                    if float(np.hypot(*moved)) > room + 1e-9:
                        continue
                    lm = np.array([co * moved[0] + si * moved[1], -si * moved[0] + co * moved[1]])
                    if _blocked(hits, lm, cfg.robot_radius) is None:
                        target, delta, near, backing = here + moved, moved, None, True
                        d = float(np.hypot(*delta))
                        heading = float(np.arctan2(delta[1], delta[0]))
                        break
            if seen is not None:
                # remember what blocked it, as a costmap's obstacle layer would
                blockers.append(
                    np.column_stack(
                        [
                            odom_pose[0] + co * seen[:, 0] - si * seen[:, 1],
                            odom_pose[1] + si * seen[:, 0] + co * seen[:, 1],
                        ]
                    )
                )
            if near is not None:
                blocked += 1
                reason = "blocked"
                break
            # the commanded motion: turn by dtheta, drive d; true motion adds noise
            track.append(_along(here, target, res))
            dtheta = wrap_angle(heading - odom_pose[2])
            odom_pose = np.array([target[0], target[1], heading])
            odom_cov = odometry_covariance(odom_cov, d, heading, cfg.odometry_noise)
            th = wrap_angle(true_pose[2] + dtheta)
            n_along, n_across = noise_rng.normal(0.0, trans_std * np.sqrt(d), size=2)
            n_rot = noise_rng.normal(0.0, rot_std * np.sqrt(d))
            ct, st = np.cos(th), np.sin(th)
            new_xy = true_pose[:2] + np.array(
                [ct * (d + n_along) - st * n_across, st * (d + n_along) + ct * n_across]
            )
            n_chk = max(2, int(np.ceil(d / 0.02)) + 1)
            seg_pts = true_pose[:2] + np.linspace(0, 1, n_chk)[1:, None] * (new_xy - true_pose[:2])
            hit = collides(world, seg_pts, cfg.robot_radius)
            if hit.any():
                collision_pts.append(seg_pts[int(np.argmax(hit))].copy())
            true_pose = np.array([new_xy[0], new_xy[1], wrap_angle(th + n_rot)])
            driven += d
            steps += 1
            k_steps += 1
            moved_any = True
            if not moved_on:
                moved_on = float(np.hypot(*(odom_pose[:2] - cleared_xy))) > 2.0 * cfg.step_m
            take_scan()
            if backing:
                blocked += 1
                reason = "blocked"
                break
            if loops and loops[-1]["scan"] == len(scans) - 1:
                reason = "loop"  # the pose estimate moved: plan again from where it is now
                break
        if reason in ("budget", "max-steps"):
            stop = reason
            break
        if driven >= cfg.budget_m - BUDGET_TOLERANCE:
            stop = "budget"
            break
        # reached, or no step towards it possible (not for a blocked step: what blocked it is
        # now an obstacle, and the next plan goes round it; max_tries gives up on the goal)
        if not waypoints or (not moved_any and reason != "blocked"):
            (reached if not waypoints else failed).append(np.asarray(goal[:2], dtype=float))
            attempt = None
        stuck = 0 if moved_any else stuck + 1
        if stuck >= 10:
            stop = "stuck"
            break
    return run_so_far(stop)


def config_record(cfg: ExploreConfig) -> dict:
    """:class:`ExploreConfig` as JSON-ready values."""
    out = asdict(cfg)
    out["odometry_noise"] = list(cfg.odometry_noise)
    return out
