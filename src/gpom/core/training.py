"""Scans -> labelled training points with uncertain inputs (paper step 1).

Every valid beam that hits something gives a hit (``y = +1``) at its range. Free samples
(``y = -1``) are laid along the beam from the hit back towards the sensor: the first
``free_offset`` short of the hit, then every ``free_spacing``; ``near_hit_offsets`` adds a few
more just short of the hit, where the wall's edge is decided. A free label is only right where
the true surface lies beyond the sample, so no free sample comes closer to a hit than
``free_noise_margin`` standard deviations of the sensor's range noise (with 2, a sample is
behind the true surface with probability 2.3% at most): a noisy range finder's free samples
start further back. A no-return reading (``inf`` or at
least the sensor's ``max_range``) gives free samples up to the sensor's
:attr:`~gpom.core.scan.SensorModel.free_length` and no hit. Invalid
beams (NaN, negative or below ``min_range``) are dropped and counted.

Each point then goes through the unscented transform of its beam (pose, range and bearing
noise; :mod:`gpom.core.uncertainty`) and becomes a Gaussian ``N(mean_i, cov_i)``.
"""

from __future__ import annotations

import itertools
import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gpom.core.scan import Scan
from gpom.core.uncertainty import HEADING_STD_LIMIT, UnscentedTransform
from gpom.errors import InputError

__all__ = [
    "TrainingSet",
    "cell_sizes",
    "check_heading_spread",
    "combine",
    "merge",
    "merge_anchor",
    "merge_keys",
    "require_points",
    "training_point_sets",
    "training_points",
]

log = logging.getLogger(__name__)

_CHUNK = 100_000  # points per unscented-transform batch (bounds the memory of sigma points)
#: A chunk of scans (a worker's unit of work) holds at most this many points before merging:
#: a dense 3-D scan (75,000 beams, 30 m rays) gives millions, so a chunk may be one scan.
CHUNK_POINTS = 2_000_000
#: A group's merged chunks are merged together once they hold this many points between them, so
#: a long log streams through in memory bounded by its map, not by its scans.
FOLD_POINTS = 8_000_000


@dataclass(frozen=True)
class TrainingSet:
    """Labelled training points with Gaussian inputs.

    ``mean [N, 2]`` and ``cov [N, 2, 2]`` of each point, ``y [N]`` (+1 hit, -1 free),
    ``scan [N]`` the index of the scan it came from, ``counts`` of what was kept and dropped,
    and ``weight [N]``, how many observations each point stands for (1 unless merged by
    :func:`merge`; default all ones).
    """

    mean: np.ndarray
    cov: np.ndarray
    y: np.ndarray
    scan: np.ndarray
    counts: dict = field(default_factory=dict)
    weight: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.weight is None:
            object.__setattr__(self, "weight", np.ones(self.y.shape[0]))

    def __len__(self) -> int:
        return int(self.y.size)

    def subset(self, idx: np.ndarray) -> TrainingSet:
        """The points at ``idx`` (indices or a boolean mask)."""
        return TrainingSet(
            self.mean[idx],
            self.cov[idx],
            self.y[idx],
            self.scan[idx],
            self.counts,
            self.weight[idx],
        )

    def shifted(self, offset: np.ndarray) -> TrainingSet:
        """The same points with means expressed relative to ``offset [2]`` (covariances kept)."""
        return TrainingSet(
            self.mean - offset, self.cov, self.y, self.scan, self.counts, self.weight
        )


def combine(
    parts: Sequence[TrainingSet],
    merge_resolution: Lattice | None = None,
    anchor: np.ndarray | None = None,
) -> TrainingSet:
    """One training set of ``parts`` in order (merged again by :func:`merge` on the lattice at
    ``anchor`` with ``merge_resolution``), with their beam counts added up and its totals
    (``hits``, ``free``, ``observations``) in ``counts``."""
    counts = dict(scans=0, empty_scans=0, invalid_beams=0, max_range_beams=0)
    for part in parts:
        for key in counts:
            counts[key] += part.counts.get(key, 0)
    training = TrainingSet(
        np.concatenate([p.mean for p in parts]),
        np.concatenate([p.cov for p in parts]),
        np.concatenate([p.y for p in parts]),
        np.concatenate([p.scan for p in parts]),
        counts,
        np.concatenate([p.weight for p in parts]),
    )
    if merge_resolution is not None and len(parts) > 1:
        training = merge(training, merge_resolution, anchor)
    counts.update(
        hits=int((training.y > 0).sum()),
        free=int((training.y < 0).sum()),
        observations=int(training.weight.sum()),
    )
    return training


Lattice = float | tuple[float, float]
"""A merge lattice's cell size [m]: one for both classes, or ``(hits, free)``; the free cells a
whole multiple of the hits' on the same corner."""


def cell_sizes(resolution: Lattice) -> tuple[float, float]:
    """``(hits, free)`` cell sizes of a merge lattice."""
    if isinstance(resolution, tuple | list):
        return float(resolution[0]), float(resolution[1])
    return float(resolution), float(resolution)


def merge_anchor(scans: Sequence[Scan], resolution: Lattice) -> np.ndarray:
    """The corner of the merge lattice of ``scans``: the corner, on a world-fixed lattice (cell
    centres at whole multiples of ``resolution``), nearest the first pose less half a cell. Exact
    data at whole cells (simulated ranges, round poses) lie mid-cell, not on an edge; the lattice
    moves with a shifted scene; and every log in one frame merges on the same cells, so a map
    continued with new scans, or two robots' maps merged, merge as one fit on all the scans.
    With free cells of their own (``(hits, free)``) the corner is the nearest such corner on the
    free cells' world-fixed lattice, so that it is on both."""
    return lattice_corner(np.asarray(scans[0].pose[: scans[0].dim], dtype=float), resolution)


def lattice_corner(point: np.ndarray, resolution: Lattice) -> np.ndarray:
    """The merge lattice's corner nearest ``point [d]`` less half a (hit) cell, on the free
    cells' world-fixed lattice too (:func:`merge_anchor`)."""
    res, free = cell_sizes(resolution)
    return free * np.round(np.asarray(point, dtype=float) / free) - 0.5 * res


def _free_distances(
    end: np.ndarray, first: np.ndarray, spacing: float, far: float | None = None
) -> tuple[np.ndarray, ...]:
    """For beams ending at ``end [B]``: free-sample distances ``first, first + spacing, ...`` short
    of the end while still in front of the sensor. Returns ``(beam index [K], distance [K])``.
    With ``far``, the spacing grows past ``far`` metres short of the end in proportion to the
    distance from it (a geometric progression of ratio ``1 + spacing / far``): free space far
    from any surface is sampled sparsely."""
    if far is not None:
        return _free_distances_far(end, first, spacing, float(far))
    n = np.where(end - first > 0, np.floor((end - first) / spacing).astype(int) + 1, 0)
    n = np.where((n > 0) & (end - first - (n - 1) * spacing <= 0), n - 1, n)  # distances > 0
    beam = np.repeat(np.arange(end.size), n)
    k = np.arange(beam.size) - np.repeat(np.cumsum(n) - n, n)
    return beam, end[beam] - first[beam] - k * spacing


def _free_distances_far(
    end: np.ndarray, first: np.ndarray, spacing: float, far: float
) -> tuple[np.ndarray, ...]:
    """:func:`_free_distances` with the spacing growing past ``far`` from the end."""
    ratio = np.log1p(spacing / far)

    def index(d: np.ndarray) -> np.ndarray:  # the sample number at distance d from the end
        d = np.maximum(d, 0.0)
        return np.where(
            d <= far, d / spacing, far / spacing + np.log(np.maximum(d, far) / far) / ratio
        )

    def distance(u: np.ndarray) -> np.ndarray:  # its inverse
        return np.where(u <= far / spacing, u * spacing, far * np.exp((u - far / spacing) * ratio))

    u0, u1 = index(first), index(end)  # end: the sensor, as far from the end as it goes
    n = np.where(end - first > 0, np.floor(u1 - u0).astype(int) + 1, 0)
    last = distance(u0 + np.maximum(n - 1, 0))
    n = np.where((n > 0) & (end - last <= 0), n - 1, n)  # distances > 0
    beam = np.repeat(np.arange(end.size), n)
    k = np.arange(beam.size) - np.repeat(np.cumsum(n) - n, n)
    return beam, end[beam] - distance(u0[beam] + k)


#: Points are merged only with points whose input spread (the root of the covariance's trace)
#: lies in the same power-of-two band, down to this floor [m]: an accurate platform's points are
#: not blurred by a noisy one's, nor a well-localised scan's by a dead-reckoned one's.
MERGE_SPREAD_FLOOR = 1e-3


def _spread_level(cov: np.ndarray) -> np.ndarray:
    spread = np.sqrt(np.clip(np.trace(cov, axis1=1, axis2=2), 0.0, None))
    return np.floor(np.log2(np.maximum(spread, MERGE_SPREAD_FLOOR))).astype(np.int64)


#: Bits of each cell coordinate in a merge key, per dimension: in 2-D cells within +-2^27 of the
#: lattice's corner (+-6,700 km at 0.05 m), in 3-D +-2^17 (+-6.5 km at 0.05 m); one bit of class
#: and six of spread band complete the 63.
_CELL_BITS = {2: 28, 3: 18}
_LEVEL_OFFSET = 32


def merge_keys(training: TrainingSet, resolution: Lattice, anchor: np.ndarray) -> np.ndarray:
    """The identity of each point's merge group, one ``int64 [N]``: its cell on the lattice
    (``resolution``, corner ``anchor``), class and band of input spread. Points of one key are
    repeated observations of one place (:func:`merge`); a merged point keeps its members' key."""
    hits, free = cell_sizes(resolution)
    dim = training.mean.shape[1]
    bits = _CELL_BITS[dim]
    side = hits if hits == free else np.where(training.y > 0, hits, free)[:, None]
    cell = np.floor((training.mean - anchor) / side)
    half = 2.0 ** (bits - 1)
    if cell.size and not np.all(np.abs(cell) < half):
        raise InputError(
            f"training points: more than {half * hits:.3g} m from the map's origin "
            "(a frame with a far origin: subtract an offset from the poses)"
        )
    cell = cell.astype(np.int64) + (1 << (bits - 1))
    level = np.clip(_spread_level(training.cov) + _LEVEL_OFFSET, 0, 63)
    key = ((training.y > 0).astype(np.int64) << 6) | level
    for k in range(dim):
        key |= cell[:, k] << (7 + bits * (dim - 1 - k))
    return key


def merge(training: TrainingSet, resolution: Lattice, anchor: np.ndarray) -> TrainingSet:
    """Merge, in each square (in 3-D cubic) cell of side ``resolution`` (a lattice with a
    corner at ``anchor``; ``(hits, free)``: free points on cells of their own size),
    for each class and each band of input spread (:data:`MERGE_SPREAD_FLOOR`), the points into
    one that carries them all.

    Hundreds of scans see the same wall and the same free space: their points in one cell are
    repeated observations of one place. The merged point's ``weight`` is its members' total (how
    many observations it stands for; :class:`gpom.core.mapper.GPOccupancyMap` draws a tile's points
    in proportion to it), and its input the weighted mean of the members' means and of their
    covariances. The members' spread within the cell (a few centimetres, below what the map
    resolves) is left out of the covariance: exact inputs (known poses, an ideal range finder)
    stay exact, and cost the tiles one quadrature node instead of a full rule. Merging merged
    points again gives what one merge of all their members gives. The merged point's ``scan`` is
    its first member's; points come out in the order of their first members.

    Not done: giving a merged point the noise of a mean of ``weight`` observations
    (``noise^2 / weight``). Measured on the development logs, it made the GP trust walls
    and free space seen hundreds of times as if every observation were independent (they are
    not: the same pose error, the same person walking by), drove the hyperparameters to their
    bounds and lost to the occupancy grid on freiburg-079 (README, "Real logs").
    """
    n = len(training)
    if n == 0:
        return training
    key = merge_keys(training, resolution, anchor)
    order = np.argsort(key, kind="stable")
    key = key[order]
    starts = np.ones(n, dtype=bool)
    starts[1:] = key[1:] != key[:-1]
    group = np.empty(n, dtype=np.int64)
    group[order] = np.cumsum(starts) - 1
    first = order[starts]  # each group's first member (lowest index: order is stable)
    g = len(first)
    w = training.weight
    total = np.bincount(group, weights=w, minlength=g)
    # the mean about each group's first member: no cancellation for maps far from the origin
    d = training.mean - training.mean[first][group]
    dim = training.mean.shape[1]
    shift = np.stack([np.bincount(group, w * d[:, k], g) for k in range(dim)], axis=1)
    shift /= total[:, None]
    pairs = [(i, j) for i in range(dim) for j in range(dim)]
    cov = (
        np.stack(
            [np.bincount(group, w * training.cov[:, i, j], g) for i, j in pairs], axis=1
        ).reshape(g, dim, dim)
        / total[:, None, None]
    )
    cov = 0.5 * (cov + cov.swapaxes(-1, -2))
    back = np.argsort(first, kind="stable")
    return TrainingSet(
        (training.mean[first] + shift)[back],
        cov[back],
        training.y[first][back],
        training.scan[first][back],
        training.counts,
        total[back],
    )


def training_points(
    scans: Sequence[Scan],
    *,
    free_spacing: float = 0.5,
    free_offset: float = 0.05,
    near_hit_offsets: Sequence[float] = (0.15, 0.3),
    free_noise_margin: float = 2.0,
    free_far: float | None = None,
    merge_resolution: Lattice | None = None,
    unscented: UnscentedTransform | None = None,
    scans_per_chunk: int = 200,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> TrainingSet:
    """Build the training set of ``scans`` (see the module notes for the sampling rule).

    The scans go in chunks of ``scans_per_chunk``, on ``workers`` processes when more than one
    (the same points, in the same order, either way); ``progress(scans done, scans)`` is called
    as each chunk is in. With ``merge_resolution`` the points are
    merged by :func:`merge` on a lattice centred on the first scan's position
    (:func:`merge_anchor`), chunk by chunk as they are made (so a long log never holds all its
    points at once) and once more at the end.
    """
    (training,) = training_point_sets(
        scans,
        np.zeros(len(scans), dtype=np.int64),
        free_spacing=free_spacing,
        free_offset=free_offset,
        near_hit_offsets=near_hit_offsets,
        free_noise_margin=free_noise_margin,
        free_far=free_far,
        merge_resolution=merge_resolution,
        unscented=unscented,
        scans_per_chunk=scans_per_chunk,
        workers=workers,
        progress=progress,
    )
    return require_points(training)


def require_points(training: TrainingSet) -> TrainingSet:
    """``training``, unless it is empty: then the scans had no usable beams (an InputError)."""
    if len(training) == 0:
        raise InputError(
            "scans: no usable beams (all empty, invalid or max-range-free of length 0)"
        )
    return training


def training_point_sets(
    scans: Sequence[Scan],
    group: np.ndarray,
    *,
    free_spacing: float = 0.5,
    free_offset: float = 0.05,
    near_hit_offsets: Sequence[float] = (0.15, 0.3),
    free_noise_margin: float = 2.0,
    free_far: float | None = None,
    merge_resolution: Lattice | None = None,
    unscented: UnscentedTransform | None = None,
    scans_per_chunk: int = 200,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    check_spread: bool = True,
) -> list[TrainingSet]:
    """:func:`training_points` of each group of ``scans`` (``group [n_scans]``: labels 0, 1,
    ...), made together (one pool of workers) and merged apart, on one lattice (so
    :func:`combine` can merge them into what all the scans give); ``scan`` indexes ``scans``.
    A group may come out empty (no usable beams). ``check_spread``: warn when some scans'
    angular spread is beyond the unscented transform's regime (:func:`check_heading_spread`)."""
    if free_spacing <= 0 or free_offset < 0 or any(d <= 0 for d in near_hit_offsets):
        raise InputError(
            "training points: free_spacing must be > 0, free_offset >= 0, near_hit_offsets > 0"
        )
    if not free_noise_margin >= 0:
        raise InputError(f"free_noise_margin: must be >= 0, got {free_noise_margin}")
    if free_far is not None and not free_far > 0:
        raise InputError(f"free_far: must be > 0 or None, got {free_far}")
    if merge_resolution is not None and not min(cell_sizes(merge_resolution)) > 0:
        raise InputError(f"merge_resolution: must be > 0 or None, got {merge_resolution}")
    if len(scans) == 0:
        raise InputError("scans: no scans given")
    if int(workers) < 1:
        raise InputError(f"workers: must be >= 1, got {workers}")
    group = np.asarray(group, dtype=np.int64)
    if group.shape != (len(scans),) or group.min() < 0:
        raise InputError(f"group: expected {len(scans)} labels >= 0, got shape {group.shape}")
    ut = unscented or UnscentedTransform()
    if check_spread:
        check_heading_spread(scans)
    anchor = None if merge_resolution is None else merge_anchor(scans, merge_resolution)
    settings = dict(
        free_spacing=free_spacing,
        free_offset=free_offset,
        near_hit_offsets=tuple(near_hit_offsets),
        free_noise_margin=free_noise_margin,
        free_far=free_far,
        unscented=ut,
    )
    n_groups = int(group.max()) + 1
    members = [np.flatnonzero(group == g) for g in range(n_groups)]
    size = _point_estimates(scans, free_spacing, free_offset, len(near_hit_offsets))
    chunks, owner = [], []
    for g, idx in enumerate(members):
        for part in _chunked(idx, size[idx], scans_per_chunk, CHUNK_POINTS):
            chunks.append(([scans[i] for i in part], part))
            owner.append(g)
    shared = (settings, merge_resolution, anchor)
    pending: list[list[TrainingSet]] = [[] for _ in range(n_groups)]
    done = [0]

    def collect(made) -> None:  # the chunks' points in order, as they come
        for (chunk, _), g, part in zip(chunks, owner, made, strict=True):
            pending[g].append(part)
            if merge_resolution is not None and sum(map(len, pending[g])) > FOLD_POINTS:
                pending[g] = [combine(pending[g], merge_resolution, anchor)]  # bounded memory
            done[0] += len(chunk)
            if progress is not None:
                progress(done[0], len(scans))

    if progress is not None:
        progress(0, len(scans))
    if workers > 1 and len(chunks) > 1:
        from concurrent.futures import ProcessPoolExecutor

        from gpom.utils.processes import exit_with_parent, worker_context

        with ProcessPoolExecutor(
            min(workers, len(chunks)),
            mp_context=worker_context(),
            initializer=exit_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            collect(pool.map(_chunk, chunks, itertools.repeat(shared)))
    else:
        collect(_chunk(chunk, shared) for chunk in chunks)
    sets = []
    dim = scans[0].dim if isinstance(scans[0], Scan) else 2
    empty = TrainingSet(np.zeros((0, dim)), np.zeros((0, dim, dim)), np.zeros(0), np.zeros(0, int))
    for g in range(n_groups):
        training = combine(pending[g] or [empty], merge_resolution, anchor)
        counts = training.counts
        if counts["invalid_beams"]:
            log.info(
                "dropped %d invalid beams (NaN, negative or below min_range)",
                counts["invalid_beams"],
            )
        log.info(
            "training points: %d hits, %d free from %d scans",
            counts["hits"],
            counts["free"],
            len(members[g]),
        )
        sets.append(training)
    return sets


def check_heading_spread(scans: Sequence[Scan]) -> bool:
    """One warning when some beams' angular spread is beyond the unscented transform's regime
    (:data:`gpom.core.uncertainty.HEADING_STD_LIMIT`); whether it warned."""
    spread = np.array(
        [
            np.sqrt(max(_rotation_variance(s), 0.0) + s.sensor.bearing_std**2)
            if isinstance(s, Scan)
            else 0.0
            for s in scans
        ]
    )
    beyond = np.flatnonzero(spread > HEADING_STD_LIMIT)
    if beyond.size:
        log.warning(
            "%d of %d scans have an angular standard deviation above %.2g rad (largest %.3g "
            "rad, scans[%d]): the unscented transform's covariances err by more than 5%% there",
            beyond.size,
            len(scans),
            HEADING_STD_LIMIT,
            spread.max(),
            int(np.argmax(spread)),
        )
    return bool(beyond.size)


def _rotation_variance(scan: Scan) -> float:
    """The largest variance of a scan's pose angles: its heading (2-D), or its roll, pitch
    and yaw (3-D)."""
    cov = scan.pose_cov
    return float(cov[2, 2]) if scan.dim == 2 else float(np.max(np.diag(cov)[3:]))


def _point_estimates(scans: Sequence[Scan], spacing: float, offset: float, near: int) -> np.ndarray:
    """About how many training points each scan gives before merging (its beams' free samples,
    hits and near-hit points): what sizes the chunks of work."""
    out = np.zeros(len(scans))
    for i, scan in enumerate(scans):
        if not isinstance(scan, Scan):  # refused with its index by _chunk_points
            continue
        r = np.nan_to_num(np.asarray(scan.ranges, dtype=float), nan=0.0, posinf=0.0)
        r = np.clip(r, 0.0, scan.sensor.free_length)
        out[i] = float(np.sum(np.maximum(r - offset, 0.0))) / spacing + r.size * (2 + near)
    return out


def _chunked(
    index: np.ndarray, size: np.ndarray, max_scans: int, max_points: float
) -> list[np.ndarray]:
    """``index`` cut into consecutive runs of at most ``max_scans`` scans and, past the first
    scan of a run, at most ``max_points`` estimated points (``size`` a scan)."""
    runs, start, total = [], 0, 0.0
    for k in range(len(index)):
        if k > start and (k - start >= max_scans or total + size[k] > max_points):
            runs.append(index[start:k])
            start, total = k, 0.0
        total += size[k]
    if len(index):
        runs.append(index[start:])
    return runs


def _chunk(chunk: tuple[list[Scan], np.ndarray], job: tuple[dict, float | None, np.ndarray | None]):
    """The (thinned) training points of one chunk of scans (a worker's unit of work)."""
    (scans, index), (settings, merge_resolution, anchor) = chunk, job
    part = _chunk_points(scans, index=index, **settings)
    return part if merge_resolution is None else merge(part, merge_resolution, anchor)


def _chunk_points(
    scans: Sequence[Scan],
    *,
    free_spacing: float,
    free_offset: float,
    near_hit_offsets: Sequence[float],
    free_noise_margin: float,
    unscented: UnscentedTransform,
    index: np.ndarray,
    free_far: float | None = None,
) -> TrainingSet:
    """The training set of ``scans``, whose indices in the whole list are ``index``."""
    ut = unscented
    counts = dict(scans=len(scans), empty_scans=0, invalid_beams=0, max_range_beams=0)
    cols: dict[str, list] = {k: [] for k in ("scan", "range", "bearing", "hit")}
    for i, scan in enumerate(scans):
        if not isinstance(scan, Scan):
            raise InputError(f"scans[{index[i]}]: expected a gpom.Scan, got {type(scan).__name__}")
        valid = scan.valid_mask()
        if scan.n_beams == 0:
            counts["empty_scans"] += 1
        counts["invalid_beams"] += int((~valid).sum())
        hit = scan.hit_mask()[valid]
        counts["max_range_beams"] += int((~hit).sum())
        r = np.where(hit, scan.ranges[valid], scan.sensor.free_length)
        cols["scan"].append(np.full(r.size, i))
        cols["range"].append(r)
        cols["bearing"].append(scan.bearings[valid])
        cols["hit"].append(hit)
    beam_scan, r, phi, hit = (np.concatenate(cols[k]) for k in ("scan", "range", "bearing", "hit"))

    sensors = [s.sensor for s in scans]
    sr = np.array([s.range_std for s in sensors])
    # free samples no closer to a hit than free_noise_margin range standard deviations
    margin = np.where(hit, free_noise_margin * sr[beam_scan], 0.0)

    # points along beams: (beam, distance from the sensor, label)
    hb = np.flatnonzero(hit)
    first = np.where(hit, np.maximum(free_offset, margin), 0.0)
    far = free_far if scans and scans[0].dim == 3 else None  # planar beams: spacing all along
    fb, fd = _free_distances(r, first, free_spacing, far)
    nb = [hb[d >= margin[hb]] for d in near_hit_offsets]
    nd = [r[b] - d for b, d in zip(nb, near_hit_offsets, strict=True)]
    beam = np.concatenate([hb, fb, *nb])
    dist = np.concatenate([r[hb], fd, *nd])
    y = np.concatenate([np.ones(hb.size), -np.ones(fb.size + sum(b.size for b in nb))])
    keep = dist > 0
    beam, dist, y = beam[keep], dist[keep], y[keep]

    pose = np.stack([s.pose for s in scans])
    pose_cov = np.stack([s.pose_cov for s in scans])
    sphi = np.array([s.bearing_std for s in sensors])
    mount = np.stack([s.mount for s in scans])
    si = beam_scan[beam]
    # range noise only where a range was measured: not on max-range beams
    range_std = np.where(hit[beam], sr[si], 0.0)

    means, covs = [], []
    for lo in range(0, beam.size, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        b, s = beam[sl], si[sl]
        m, c = ut.transform_beam_points(
            pose, pose_cov, r[b], phi[b], range_std[sl], sphi[s], dist[sl] / r[b], mount, scan=s
        )
        means.append(m)
        covs.append(c)
    if not means:
        d = scans[0].dim if len(scans) else 2
        return TrainingSet(np.zeros((0, d)), np.zeros((0, d, d)), y, index[si], counts)
    return TrainingSet(np.concatenate(means), np.concatenate(covs), y, index[si], counts)
