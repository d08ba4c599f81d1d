"""Path costs over free space and the next best view.

**Path cost** (:func:`path_costs`): the robot, a disc of ``robot_radius``, may stand on a free cell
whose centre is farther than ``robot_radius`` from the centre of every obstacle cell
(``scipy.ndimage.distance_transform_edt``; obstacles default to every cell that is not free, so the
free space is eroded by the radius). Moves are 8-connected between such cells, a step across a
side costing one cell size and a diagonal ``sqrt(2)`` of it; a diagonal needs both cells beside it
traversable (no corner cutting, unless ``corner_cutting``). The cost of a cell is its shortest path
length [m] from the start (``scipy.sparse.csgraph.dijkstra``), ``inf`` if unreachable.

**Next best view** (:func:`next_best_view`): candidates (default: the frontier goals of
:mod:`gpom.explore.frontiers`, optionally plus a seeded sample of free cells) are scored by a gain
(:mod:`gpom.explore.gain`) and their path cost, and the best utility wins:

- ``utility="difference"``: ``gain - lambda_ * cost`` (gain and cost traded at ``lambda_`` gain
  units per metre);
- ``utility="exponential"``: ``gain * exp(-lambda_ * cost)`` (González-Baños & Latombe 2002);
- ``utility="explore_lite"``: ``gain_scale * gain - potential_scale * cost``, the form of the
  frontier cost of ROS's explore_lite (``potential_scale * distance - gain_scale * size``, lowest
  first), with its defaults 3 and 1; with ``gain="frontier_size"`` (the frontier's size in metres,
  cells times resolution) it is explore_lite's rule, except that the distance here is the path
  length, not the straight line to the frontier's nearest cell.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from gpom.errors import InputError
from gpom.explore.frontiers import Frontier, frontiers
from gpom.explore.gain import scan_information, variance_reduction
from gpom.explore.raster import as_raster

__all__ = [
    "CandidateTable",
    "NextBestView",
    "Path",
    "PathCosts",
    "next_best_view",
    "path_costs",
    "plan_path",
    "traversable_mask",
]

_SQRT2 = float(np.sqrt(2.0))


@dataclass(frozen=True)
class Path:
    """A path over the raster: ``cells int [K, 2]`` as ``(row, col)`` from start to goal, and its
    ``length`` [m]."""

    cells: np.ndarray
    length: float


@dataclass(frozen=True)
class PathCosts:
    """Shortest path lengths from one start cell.

    Attributes
    ----------
    costs : ``[ny, nx]`` path length [m] from ``start``; ``inf`` where unreachable.
    predecessors : ``int [ny, nx]``: flat index of the previous cell on the shortest path, -1 for
        the start and unreachable cells.
    traversable : ``bool [ny, nx]``: where the robot may stand.
    start : the start cell ``(row, col)`` (the nearest traversable cell to the one asked for).
    resolution : cell size [m].
    """

    costs: np.ndarray
    predecessors: np.ndarray
    traversable: np.ndarray
    start: tuple[int, int] | None
    resolution: float

    def path_to(self, goal: tuple[int, int]) -> Path | None:
        """The shortest path to cell ``goal = (row, col)``, None if unreachable."""
        r, c = (int(v) for v in goal)
        ny, nx = self.costs.shape
        if not (0 <= r < ny and 0 <= c < nx):
            raise InputError(f"goal: cell {goal} lies outside the raster {self.costs.shape}")
        if not np.isfinite(self.costs[r, c]):
            return None
        pred = self.predecessors.ravel()
        chain = [r * nx + c]
        while pred[chain[-1]] >= 0:
            chain.append(int(pred[chain[-1]]))
        flat = np.array(chain[::-1], dtype=np.intp)
        return Path(np.column_stack([flat // nx, flat % nx]), float(self.costs[r, c]))


def traversable_mask(
    free_mask: np.ndarray,
    robot_radius: float = 0.0,
    resolution: float = 1.0,
    obstacles: np.ndarray | None = None,
) -> np.ndarray:
    """Cells ``bool [ny, nx]`` the robot may stand on: free, and with their centre farther than
    ``robot_radius`` [m] from every obstacle cell's centre (``obstacles`` default: ``~free_mask``).
    """
    free = np.asarray(free_mask, dtype=bool)
    if free.ndim != 2 or free.size == 0:
        raise InputError(f"free_mask: expected a non-empty [ny, nx] array, got {free.shape}")
    if not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"resolution: must be finite and > 0, got {resolution}")
    if not (np.isfinite(robot_radius) and robot_radius >= 0):
        raise InputError(f"robot_radius: must be finite and >= 0, got {robot_radius}")
    obst = ~free if obstacles is None else np.asarray(obstacles, dtype=bool)
    if obst.shape != free.shape:
        raise InputError(f"obstacles: expected shape {free.shape}, got {obst.shape}")
    if robot_radius == 0 or not obst.any():
        return free & ~obst
    clearance = ndimage.distance_transform_edt(~obst) * resolution
    return free & (clearance > robot_radius)


def _grid_graph(ok: np.ndarray, resolution: float, corner_cutting: bool) -> coo_matrix:
    """The 8-connected graph of the traversable cells (one direction per edge)."""
    ny, nx = ok.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    src, dst, w = [], [], []

    def add(a_ok, a_idx, b_idx, weight):
        src.append(a_idx[a_ok])
        dst.append(b_idx[a_ok])
        w.append(np.full(int(a_ok.sum()), weight))

    add(ok[:, :-1] & ok[:, 1:], idx[:, :-1], idx[:, 1:], resolution)  # right
    add(ok[:-1, :] & ok[1:, :], idx[:-1, :], idx[1:, :], resolution)  # up
    diag = _SQRT2 * resolution
    up_right = ok[:-1, :-1] & ok[1:, 1:]
    up_left = ok[:-1, 1:] & ok[1:, :-1]
    if not corner_cutting:
        up_right = up_right & ok[1:, :-1] & ok[:-1, 1:]
        up_left = up_left & ok[:-1, :-1] & ok[1:, 1:]
    add(up_right, idx[:-1, :-1], idx[1:, 1:], diag)
    add(up_left, idx[:-1, 1:], idx[1:, :-1], diag)
    s, d, ww = np.concatenate(src), np.concatenate(dst), np.concatenate(w)
    return coo_matrix((ww, (s, d)), shape=(ny * nx, ny * nx)).tocsr()


def path_costs(
    free_mask: np.ndarray,
    start: tuple[int, int],
    robot_radius: float = 0.0,
    resolution: float = 1.0,
    *,
    obstacles: np.ndarray | None = None,
    corner_cutting: bool = False,
    keep_open: np.ndarray | None = None,
) -> PathCosts:
    """Shortest path lengths [m] from ``start`` to every cell over the traversable free space.

    Parameters
    ----------
    free_mask : ``bool [ny, nx]``, where the robot may go (before inflating obstacles).
    start : the robot's cell ``(row, col)``; when it is not traversable (inside the inflated
        margin) the nearest traversable cell is used instead (``PathCosts.start``).
    robot_radius : [m]; cells closer than this to an obstacle are not traversable.
    resolution : cell size [m].
    obstacles : ``bool [ny, nx]`` cells the radius keeps clear of (default ``~free_mask``; pass
        the occupied cells to let the robot drive up to unknown space).
    corner_cutting : allow a diagonal step past a blocked side cell.
    keep_open : ``bool [ny, nx]`` cells traversable whatever the radius, unless they are
        obstacles (the cells a robot's centre has passed: it fitted there, and the way it came
        stays open when the map's walls thicken as it sees them again).

    Returns
    -------
    :class:`PathCosts`.
    """
    ok = traversable_mask(free_mask, robot_radius, resolution, obstacles)
    if keep_open is not None:
        keep = np.asarray(keep_open, dtype=bool)
        if keep.shape != ok.shape:
            raise InputError(f"keep_open: expected shape {ok.shape}, got {keep.shape}")
        obst = ~np.asarray(free_mask, dtype=bool) if obstacles is None else obstacles
        ok = ok | (keep & ~np.asarray(obst, dtype=bool))
    ny, nx = ok.shape
    r, c = (int(v) for v in start)
    if not (0 <= r < ny and 0 <= c < nx):
        raise InputError(f"start: cell {start} lies outside the raster {ok.shape}")
    costs = np.full(ok.shape, np.inf)
    preds = np.full(ok.shape, -1, dtype=np.intp)
    if not ok.any():
        return PathCosts(costs, preds, ok, None, float(resolution))
    if not ok[r, c]:
        _, (ir, ic) = ndimage.distance_transform_edt(~ok, return_indices=True)
        r, c = int(ir[r, c]), int(ic[r, c])
    graph = _grid_graph(ok, float(resolution), corner_cutting)
    dist, pred = dijkstra(graph, directed=False, indices=r * nx + c, return_predecessors=True)
    costs = dist.reshape(ny, nx)
    preds = np.where(pred < 0, -1, pred).astype(np.intp).reshape(ny, nx)
    return PathCosts(costs, preds, ok, (r, c), float(resolution))


def plan_path(
    free_mask: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    robot_radius: float = 0.0,
    resolution: float = 1.0,
    **kwargs,
) -> Path | None:
    """The shortest path from cell ``start`` to cell ``goal`` (both ``(row, col)``) as
    :func:`path_costs` defines it; None if ``goal`` is unreachable. ``kwargs`` go to
    :func:`path_costs`."""
    return path_costs(free_mask, start, robot_radius, resolution, **kwargs).path_to(goal)


@dataclass(frozen=True)
class CandidateTable:
    """Every candidate view's score.

    Attributes
    ----------
    poses : ``[N, 3]`` (x, y, heading) [m, rad]; the heading is the best of those tried.
    cells : ``int [N, 2]`` ``(row, col)``.
    gain, cost, utility : ``[N]``; the cost is the path length [m] (``inf``: unreachable, utility
        ``-inf``).
    source : ``[N]`` ``"frontier"``, ``"unexplored"`` (``extra_frontiers``), ``"sample"`` or
        ``"given"``.
    frontier : ``int [N]``: index into ``NextBestView.frontiers``, -1 for other candidates.
    excluded : ``bool [N]``: within ``exclude_radius`` of an excluded point (utility ``-inf``).
    """

    poses: np.ndarray
    cells: np.ndarray
    gain: np.ndarray
    cost: np.ndarray
    utility: np.ndarray
    source: np.ndarray
    frontier: np.ndarray
    excluded: np.ndarray | None = None


@dataclass(frozen=True)
class NextBestView:
    """The chosen view.

    Attributes
    ----------
    pose : ``(x, y, heading)`` ``[3]``, None when no candidate is reachable.
    utility : its utility (``-inf`` when none).
    path : the path to it from the robot (:class:`Path`), None when none.
    index : its row in ``table``, -1 when none.
    table : :class:`CandidateTable` of every candidate.
    frontiers : the map's frontiers (when candidates were generated from them).
    costs : the :class:`PathCosts` from the robot (paths to any other candidate).
    """

    pose: np.ndarray | None
    utility: float
    path: Path | None
    index: int
    table: CandidateTable
    frontiers: list[Frontier] = field(default_factory=list)
    costs: PathCosts | None = None


class _Snap:
    """Where a candidate cell moves to: the reachable cell nearest it, within ``limit`` [m].

    The distance is measured through the free cells (8-connected, corners cut; a path of free
    cells too close to obstacles for the robot, the margin the radius erodes, or a gap the
    robot does not fit through), so a candidate does not snap through a wall; a candidate on a
    cell that is not free (given candidates) takes the nearest reachable cell in a straight
    line. Reachable cells stay where they are.
    """

    def __init__(self, free: np.ndarray, reach: np.ndarray, resolution: float, limit: float):
        self.reach, self.res, self.limit = reach, float(resolution), float(limit)
        ny, nx = reach.shape
        self.dist = np.full(reach.size, np.inf)
        self.near = np.full(reach.size, -1, dtype=np.intp)
        src = np.flatnonzero(reach)
        if src.size:
            graph = _grid_graph(free | reach, self.res, corner_cutting=True)
            d, _, sources = dijkstra(
                graph,
                directed=False,
                indices=src,
                min_only=True,
                return_predecessors=True,
                limit=self.limit + 1e-9,
            )
            ok = np.isfinite(d)
            self.dist[ok], self.near[ok] = d[ok], sources[ok]
        self.dist, self.near = self.dist.reshape(ny, nx), self.near.reshape(ny, nx)
        self.free = free
        self._line = None

    def cells(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Snapped ``(rows, cols)``; -1 where no reachable cell is near enough."""
        flat = self.near[rows, cols].copy()
        off = ~self.free[rows, cols] & ~self.reach[rows, cols]
        if off.any() and self.reach.any():
            if self._line is None:
                d, (ir, ic) = ndimage.distance_transform_edt(~self.reach, return_indices=True)
                self._line = (d * self.res, ir * self.reach.shape[1] + ic)
            d, idx = self._line
            flat[off] = np.where(
                d[rows[off], cols[off]] <= self.limit + 1e-9, idx[rows[off], cols[off]], -1
            )
        nx = self.reach.shape[1]
        return np.where(flat >= 0, flat // nx, -1), np.where(flat >= 0, flat % nx, -1)

    def frontier(self, f: Frontier) -> tuple[int, int] | None:
        """The reachable cell nearest any of a frontier's cells (None if none is near enough)."""
        d = self.dist[f.cells[:, 0], f.cells[:, 1]]
        k = int(np.argmin(d))
        if not np.isfinite(d[k]):
            return None
        flat = int(self.near[f.cells[k, 0], f.cells[k, 1]])
        return flat // self.reach.shape[1], flat % self.reach.shape[1]


def next_best_view(
    map_,
    robot_pose,
    candidates: np.ndarray | None = None,
    *,
    gain: str = "mi",
    utility: str = "difference",
    lambda_: float = 0.1,
    n_beams: int = 36,
    max_range: float = 10.0,
    fov: float = 2.0 * np.pi,
    n_headings: int = 8,
    robot_radius: float = 0.0,
    min_frontier_size: int = 1,
    n_samples: int = 0,
    seed: int = 0,
    snap_distance: float | None = None,
    potential_scale: float = 3.0,
    gain_scale: float = 1.0,
    gain_kwargs: dict | None = None,
    min_distance: float = 0.0,
    keep_open: np.ndarray | None = None,
    exclude: np.ndarray | None = None,
    exclude_radius: float = 0.5,
    exclude_sources: tuple[str, ...] = ("frontier", "sample", "given"),
    frontier_gap: int = 0,
    frontier_width: int = 1,
    frontier_variance: float | None = None,
    extra_frontiers: list[Frontier] | None = None,
) -> NextBestView:
    """Choose where to look next: the candidate of best utility (module docstring).

    Parameters
    ----------
    map_ : any map :func:`~gpom.explore.raster.as_raster` takes.
    robot_pose : ``(x, y[, heading])`` of the robot.
    candidates : view poses ``[N, 2|3]`` [m]; default: the frontier goals (plus ``n_samples`` free
        cells drawn with ``seed``). A candidate the robot cannot reach is moved to the nearest
        reachable cell within ``snap_distance`` (default ``robot_radius`` plus two cells) through
        free space (:class:`_Snap`), else it is unreachable; a frontier whose goal cell has no
        reachable cell that near takes the reachable cell nearest any of its cells.
    gain : ``"mi"`` (:func:`~gpom.explore.gain.scan_information`), ``"variance"`` or
        ``"entropy"`` (:func:`~gpom.explore.gain.variance_reduction`), or ``"frontier_size"``
        (explore_lite's: the frontier's size [m]; 0 for other candidates).
    utility : ``"difference"``, ``"exponential"`` or ``"explore_lite"``.
    lambda_ : weight of the path cost [gain units per metre; ``"exponential"``: per metre].
    n_beams, max_range, fov : the scan the gain assumes. With ``fov < 2 pi`` each candidate is
        tried at ``n_headings`` headings (evenly round the circle) and keeps its best; a full
        circle is tried once, at heading 0 (or the given heading).
    robot_radius : [m], for the path costs (occupied cells are inflated; unknown ones are not
        driven through but not inflated either, so frontier goals stay reachable).
    min_frontier_size : frontier clusters smaller than this are no candidates.
    n_samples, seed : free cells added to the default candidates.
    potential_scale, gain_scale : the ``"explore_lite"`` weights.
    gain_kwargs : more arguments for the gain function (``delta_occ``, ``noise_variance``,
        ``clear_free``, ...).
    min_distance : candidates whose path is shorter than this [m] are not chosen (utility
        ``-inf``; a closed loop that stands on its best view would choose it again).
    keep_open : cells traversable whatever the radius (:func:`path_costs`).
    exclude, exclude_radius : points ``[K, 2]`` [m]: candidates (where they snapped to) within
        ``exclude_radius`` of one are not chosen (utility ``-inf``; a closed loop's goals that
        failed, or that it reached and would choose again).
    exclude_sources : the candidates ``exclude`` applies to, by source (``"frontier"``,
        ``"sample"``, ``"given"``).
    frontier_gap, frontier_width, frontier_variance : :func:`~gpom.explore.frontiers.frontiers`'
        ``gap``, ``min_width`` and ``unknown_variance``.
    extra_frontiers : more frontiers (found by other rules) whose goals are candidates too, of
        source ``"unexplored"`` (with ``candidates`` None; appended to ``frontiers``).

    Returns
    -------
    :class:`NextBestView`.
    """
    raster = as_raster(map_)
    res = raster.resolution
    rp = np.asarray(robot_pose, dtype=float).ravel()
    if rp.size not in (2, 3) or not np.all(np.isfinite(rp)):
        raise InputError(f"robot_pose: expected finite (x, y[, heading]), got {robot_pose}")
    if utility not in ("difference", "exponential", "explore_lite"):
        raise InputError(
            f"utility: expected 'difference', 'exponential' or 'explore_lite', got {utility!r}"
        )
    if gain not in ("mi", "variance", "entropy", "frontier_size"):
        raise InputError(
            f"gain: expected 'mi', 'variance', 'entropy' or 'frontier_size', got {gain!r}"
        )
    if not (np.isfinite(lambda_) and lambda_ >= 0):
        raise InputError(f"lambda_: must be finite and >= 0, got {lambda_}")
    rr, rc, inside = raster.cell_of(rp[:2])
    if not inside:
        raise InputError(f"robot_pose: {rp[:2]} lies outside the map")
    pc = path_costs(
        raster.free,
        (int(rr), int(rc)),
        robot_radius,
        res,
        obstacles=raster.occupied,
        keep_open=keep_open,
    )

    found: list[Frontier] = []
    if candidates is None:
        found = frontiers(
            raster,
            min_size=min_frontier_size,
            gap=frontier_gap,
            min_width=frontier_width,
            unknown_variance=frontier_variance,
        )
        source = ["frontier"] * len(found)
        if extra_frontiers:
            found = found + list(extra_frontiers)
            source += ["unexplored"] * len(extra_frontiers)
        cells = [np.array([f.goal_cell for f in found], dtype=np.intp).reshape(-1, 2)]
        front = list(range(len(found)))
        if n_samples > 0:
            fr, fcol = np.nonzero(pc.traversable)
            if fr.size:
                pick = np.random.default_rng(seed).choice(
                    fr.size, size=min(int(n_samples), fr.size), replace=False
                )
                cells.append(np.column_stack([fr[np.sort(pick)], fcol[np.sort(pick)]]))
                source += ["sample"] * len(pick)
                front += [-1] * len(pick)
        cells = np.concatenate(cells)
        headings = np.zeros(len(cells))
        given_heading = False
    else:
        cand = np.atleast_2d(np.asarray(candidates, dtype=float))
        if cand.ndim != 2 or cand.shape[1] not in (2, 3) or not np.all(np.isfinite(cand)):
            raise InputError(f"candidates: expected finite [N, 2|3], got {cand.shape}")
        cr, cc, cin = raster.cell_of(cand[:, :2])
        if not cin.all():
            raise InputError("candidates: some lie outside the map")
        cells = np.column_stack([cr, cc])
        headings = cand[:, 2] if cand.shape[1] == 3 else np.zeros(len(cand))
        given_heading = cand.shape[1] == 3
        source = ["given"] * len(cand)
        front = [-1] * len(cand)

    limit = robot_radius + 2.0 * res if snap_distance is None else float(snap_distance)
    snap = _Snap(raster.free, np.isfinite(pc.costs), res, limit)
    sr, sc = snap.cells(cells[:, 0], cells[:, 1])
    for k, f in enumerate(front):
        if f >= 0 and sr[k] < 0:  # the goal cell is too far: the frontier's nearest cell
            cell = snap.frontier(found[f])
            if cell is not None:
                sr[k], sc[k] = cell
    n = len(cells)
    reach = sr >= 0
    xy = raster.centre(np.where(reach, sr, cells[:, 0]), np.where(reach, sc, cells[:, 1]))
    xy = xy.reshape(n, 2)
    if fov < 2.0 * np.pi - 1e-12 and not given_heading:
        tries = np.arange(max(1, int(n_headings))) * (2.0 * np.pi / max(1, int(n_headings)))
    else:
        tries = np.zeros(1)
    gains = np.zeros(n)
    best_heading = headings.copy()
    if n and gain != "frontier_size":
        kw = dict(gain_kwargs or {})
        poses = np.column_stack(
            [
                np.repeat(xy, len(tries), axis=0),
                (headings[:, None] + tries[None, :]).ravel(),
            ]
        )
        if gain == "mi":
            g = scan_information(raster, poses, n_beams, max_range, fov=fov, **kw)
        else:
            g = variance_reduction(raster, poses, n_beams, max_range, fov=fov, measure=gain, **kw)
        g = np.asarray(g, dtype=float).reshape(n, len(tries))
        k = np.argmax(g, axis=1)
        gains = g[np.arange(n), k]
        best_heading = poses[:, 2].reshape(n, len(tries))[np.arange(n), k]
    elif n:
        sizes = np.array([found[f].size if f >= 0 else 0 for f in front], dtype=float)
        gains = sizes * res
    costs = np.where(reach, pc.costs[np.maximum(sr, 0), np.maximum(sc, 0)], np.inf)
    with np.errstate(invalid="ignore", over="ignore"):
        if utility == "difference":
            util = gains - lambda_ * costs
        elif utility == "exponential":
            util = gains * np.exp(-lambda_ * costs)
        else:
            util = gain_scale * gains - potential_scale * costs
    excluded = np.zeros(n, dtype=bool)
    if exclude is not None and n:
        ex = np.asarray(exclude, dtype=float).reshape(-1, 2)
        if len(ex):
            d2 = ((xy[:, None, :] - ex[None, :, :]) ** 2).sum(-1)
            excluded = np.any(d2 < float(exclude_radius) ** 2, axis=1)
            excluded &= np.isin(np.array(source, dtype=str), list(exclude_sources))
    util = np.where(np.isfinite(costs) & (costs >= min_distance) & ~excluded, util, -np.inf)
    table = CandidateTable(
        poses=np.column_stack([xy, best_heading]) if n else np.zeros((0, 3)),
        cells=np.column_stack([np.where(reach, sr, cells[:, 0]), np.where(reach, sc, cells[:, 1])])
        if n
        else np.zeros((0, 2), dtype=np.intp),
        gain=gains,
        cost=costs,
        utility=util,
        source=np.array(source, dtype=str),
        frontier=np.array(front, dtype=np.intp),
        excluded=excluded,
    )
    if n == 0 or not np.isfinite(util).any():
        return NextBestView(None, -np.inf, None, -1, table, found, pc)
    best = int(np.argmax(util))
    path = pc.path_to(tuple(table.cells[best]))
    return NextBestView(table.poses[best].copy(), float(util[best]), path, best, table, found, pc)
