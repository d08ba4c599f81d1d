"""OctoMap as a baseline: what users would pick instead of gpom (needs ``gpom[octomap]``).

`OctoMap <https://octomap.github.io>`_ (Hornung et al., 2013) is the usual probabilistic
occupancy map of robotics: an octree of voxels, each holding a clamped log-odds occupancy,
updated by ray casting from the sensor to each measured end point. It runs through the
``octomap-python`` wheel (import name ``octomap``): in 3-D on the scans' point clouds as they
are, and for planar scans on one layer of voxels.

How a 3-D scan goes in: its sensor origin and beam end points, as they are. How a planar scan
goes in: every point lies in the plane ``z = resolution / 2``, the middle of
the voxel layer ``0 <= z < resolution``, and queries are made on the same plane. The sensor
origin is the mount pose composed with the scan's pose *mean*. Each scan is one call of
``OcTree.insertPointCloud`` (no ``discretize``, as octomap_server inserts clouds): every voxel a
beam crosses gets one *miss* update, the voxel holding a hit one *hit* update, at most one update
per voxel per scan, occupied winning over free. A no-return reading (``inf`` or
``>= max_range``) frees the voxels up to the sensor's ``free_length`` and marks nothing
occupied (octomap's ``maxrange`` truncation; the voxel holding the truncated end is not freed,
as in OctoMap). When a scan mixes no-return readings with hits farther than ``free_length``
(OctoMap's ``maxrange`` would truncate those hits too), its update is computed in a scratch tree
and applied voxel by voxel, as octomap_server does with its free-only "ground" points. Invalid
readings (NaN, negative, below ``min_range``) are skipped and counted. Voxels are aligned to
multiples of ``resolution``; voxels never observed read p = 0.5.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from gpom.baselines.log_odds import GridProbability
from gpom.core.geometry import beam_points
from gpom.core.scan import Scan
from gpom.errors import GpomError, InputError, NotFittedError

__all__ = ["OCTOMAP_MISSING", "OctoMapBaseline", "OctoMapMissingError", "import_octomap"]

logger = logging.getLogger(__name__)

OCTOMAP_MISSING = "OctoMap baseline needs the optional extra: pip install 'gpom[octomap]'"

#: OctoMap keys are 16 bit: voxel indices ``floor(x / resolution)`` in ``[-2**15, 2**15)``.
_KEY_HALF = 1 << 15
#: A hit this close to ``free_length`` (relative) takes the exact, slower path (float32 norms).
_MAXRANGE_MARGIN = 1e-5


class OctoMapMissingError(GpomError, ImportError):
    """The optional ``octomap-python`` package is not installed."""


def import_octomap() -> Any:
    try:
        import octomap
    except ImportError as exc:
        raise OctoMapMissingError(OCTOMAP_MISSING) from exc
    return octomap


class OctoMapBaseline:
    """OctoMap occupancy octree built from scans: 3-D ones as they are, planar ones on the scan
    plane, where they are queried.

    Same interface as :class:`gpom.baselines.log_odds.OccupancyGridMap`: ``fit(scans,
    bounds=None)``, then ``predict_proba(points [M, d]) -> [M]`` (0.5 where no voxel was observed).
    The defaults are OctoMap's (``OccupancyOcTreeBase``; octomap_server's
    ``sensor_model/min``/``max`` are 0.12 and 0.97).

    Parameters
    ----------
    resolution : voxel size [m].
    prob_hit : occupancy probability of a hit update (log-odds 0.85).
    prob_miss : occupancy probability of a miss update (log-odds -0.41).
    clamping_thres_min, clamping_thres_max : clamping bounds of a voxel's probability
        (log-odds -2 and 3.5).

    Attributes (after ``fit``)
    --------------------------
    tree_ : the ``octomap.OcTree``.
    z_ : height of the scan plane [m] (planar scans).
    dim_ : 2 (planar scans) or 3.
    bounds_ : ``(x0, y0, x1, y1)`` (3-D: ``(x0, y0, z0, x1, y1, z1)``): the ``bounds`` given,
        else the box holding every sensor position and beam end, snapped outwards to the
        resolution; 0.5 outside.
    n_scans_, n_beams_, n_hits_, n_max_range_, n_invalid_ : counts of what was integrated.
    n_scratch_scans_ : scans whose update went through a scratch tree (see module notes).
    """

    def __init__(
        self,
        resolution: float = 0.1,
        prob_hit: float = 0.7,
        prob_miss: float = 0.4,
        clamping_thres_min: float = 0.1192,
        clamping_thres_max: float = 0.971,
    ) -> None:
        self.resolution = resolution
        self.prob_hit = prob_hit
        self.prob_miss = prob_miss
        self.clamping_thres_min = clamping_thres_min
        self.clamping_thres_max = clamping_thres_max

    # ------------------------------------------------------------------ fitting
    def _check_params(self) -> float:
        res = float(self.resolution)
        if not (np.isfinite(res) and res > 0):
            raise InputError(f"resolution: must be finite and > 0, got {self.resolution}")
        if not 0.5 < self.prob_hit < 1.0:
            raise InputError(f"prob_hit: must be in (0.5, 1), got {self.prob_hit}")
        if not 0.0 < self.prob_miss < 0.5:
            raise InputError(f"prob_miss: must be in (0, 0.5), got {self.prob_miss}")
        if not 0.0 < self.clamping_thres_min < 0.5 < self.clamping_thres_max < 1.0:
            raise InputError(
                "clamping_thres_min/max: need 0 < min < 0.5 < max < 1, got "
                f"{self.clamping_thres_min}, {self.clamping_thres_max}"
            )
        return res

    def fit(
        self,
        scans: Sequence[Scan],
        bounds: tuple[float, ...] | None = None,
    ) -> OctoMapBaseline:
        """Insert ``scans`` into a fresh octree, one point cloud per scan.

        Parameters
        ----------
        scans : the scans (their pose means are used), all 2-D or all 3-D.
        bounds : ``(x0, y0, x1, y1)`` (3-D: ``(x0, y0, z0, x1, y1, z1)``) of the map;
            predictions outside are 0.5. Whole beams are inserted (the octree is unbounded;
            OctoMap's own bounding box would drop beams ending outside it). Default: the box
            of the data, snapped outwards.

        Returns
        -------
        self
        """
        octomap = import_octomap()
        res = self._check_params()
        scans = list(scans)
        if not scans:
            raise InputError("scans: need at least one scan")
        for i, scan in enumerate(scans):
            if not isinstance(scan, Scan):
                raise InputError(f"scans[{i}]: expected a Scan, got {type(scan)}")
        dim = scans[0].dim
        if any(scan.dim != dim for scan in scans):
            raise InputError("scans: mixes 2-D and 3-D scans")
        if bounds is not None:
            b = tuple(float(v) for v in bounds)
            if len(b) != 2 * dim or not (
                np.isfinite(b).all() and all(b[dim + k] > b[k] for k in range(dim))
            ):
                names = "x0 < x1 and y0 < y1" if dim == 2 else "x0 < x1, y0 < y1 and z0 < z1"
                raise InputError(f"bounds: need finite {names}, got {bounds}")

        z = 0.5 * res
        tree = octomap.OcTree(res)
        tree.setProbHit(float(self.prob_hit))
        tree.setProbMiss(float(self.prob_miss))
        tree.setClampingThresMin(float(self.clamping_thres_min))
        tree.setClampingThresMax(float(self.clamping_thres_max))

        n_hits = n_max_range = n_invalid = n_scratch = 0
        lo, hi = np.full(dim, np.inf), np.full(dim, -np.inf)
        for scan in scans:
            valid = scan.valid_mask()
            hit = scan.hit_mask()
            no_ret = valid & ~hit
            n_invalid += int(valid.size - valid.sum())
            n_hits += int(hit.sum())
            n_max_range += int(no_ret.sum())
            origin, direction = _rays(scan)
            hits = origin + scan.ranges[hit, None] * direction[hit]
            free_length = scan.sensor.free_length
            no_ret_dir = direction[no_ret]
            ends = np.vstack([origin, hits, origin + free_length * no_ret_dir])
            lo, hi = np.minimum(lo, ends.min(axis=0)), np.maximum(hi, ends.max(axis=0))
            if dim == 2:  # on the voxel layer's middle plane
                origin, hits, no_ret_dir = (
                    _lift(origin[None], z)[0],
                    _lift(hits, z),
                    _lift(no_ret_dir, 0.0),
                )
            n_scratch += _insert_scan(octomap, tree, origin, hits, no_ret_dir, free_length)
        tree.updateInnerOccupancy()  # insertion ran with lazy_eval

        if bounds is None:
            b = (*(np.floor(lo / res) * res), *((np.floor(hi / res) + 1.0) * res))
        self.tree_ = tree
        self.z_ = z
        self.dim_ = dim
        self.bounds_ = tuple(float(v) for v in b)
        self.n_scans_ = len(scans)
        self.n_beams_ = int(sum(scan.n_beams for scan in scans))
        self.n_hits_ = n_hits
        self.n_max_range_ = n_max_range
        self.n_invalid_ = n_invalid
        self.n_scratch_scans_ = n_scratch
        if n_invalid:
            logger.info("skipped %d invalid beams (NaN, negative or below min_range)", n_invalid)
        logger.debug(
            "octree at %.3g m from %d scans: %d voxels", res, len(scans), tree.getNumLeafNodes()
        )
        return self

    # ------------------------------------------------------------------ prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "tree_"):
            raise NotFittedError("OctoMapBaseline: call fit(scans) first")

    def predict_log_odds(self, points: np.ndarray) -> np.ndarray:
        """Log-odds of the voxel at each of ``points [M, d]`` (planar maps: on the scan plane)
        -> ``[M]``; 0 where no voxel exists and outside ``bounds_``."""
        self._check_fitted()
        octomap = import_octomap()
        dim = getattr(self, "dim_", 2)
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != dim:
            raise InputError(f"points: expected shape [N, {dim}], got {pts.shape}")
        res = float(self.resolution)
        b = np.array(self.bounds_)
        with np.errstate(invalid="ignore"):
            idx = np.floor(pts / res)
            inside = np.all(
                (pts >= b[:dim])
                & (pts < b[dim:])
                & (np.abs(idx + 0.5) < _KEY_HALF),  # in the tree's key range (and not NaN)
                axis=1,
            )
        out = np.zeros(pts.shape[0])
        if not inside.any():
            return out
        # one search per distinct voxel, at its centre
        key = np.zeros(int(inside.sum()), dtype=np.int64)
        for k in range(dim):
            key = key << 16 | (idx[inside, k].astype(np.int64) + _KEY_HALF)
        voxels, inverse = np.unique(key, return_inverse=True)
        centres = np.empty((voxels.size, 3))
        centres[:, 2] = self.z_
        for k in range(dim):
            shift = 16 * (dim - 1 - k)
            centres[:, k] = (((voxels >> shift) & 0xFFFF) - _KEY_HALF + 0.5) * res
        values = np.zeros(voxels.size)
        search, missing = self.tree_.search, octomap.NullPointerException
        for j, c in enumerate(centres.tolist()):
            try:
                values[j] = search(tuple(c)).getLogOdds()
            except missing:  # no node: never observed
                pass
        out[inside] = values[inverse.ravel()]
        return out

    def predict_proba(self, points: np.ndarray) -> np.ndarray:
        """Occupancy probability of the voxel at each of ``points [M, 2]`` -> ``[M]``; 0.5 where
        no voxel exists (never observed) and outside ``bounds_``."""
        lo = self.predict_log_odds(points)
        return 0.5 * (1.0 + np.tanh(0.5 * lo))

    def probability_grid(self) -> GridProbability:
        """The map over ``bounds_`` on the voxel lattice: ``(probability [ny, nx], origin,
        resolution)``, row 0 at the lowest y (planar maps)."""
        self._check_fitted()
        if getattr(self, "dim_", 2) != 2:
            raise InputError("probability_grid: a planar map's; query a 3-D map's voxels instead")
        res = float(self.resolution)
        x0, y0, x1, y1 = self.bounds_
        gx0, gy0 = np.floor(x0 / res) * res, np.floor(y0 / res) * res
        nx = max(1, int(np.ceil((x1 - gx0) / res - 1e-9)))
        ny = max(1, int(np.ceil((y1 - gy0) / res - 1e-9)))
        cx = gx0 + (np.arange(nx) + 0.5) * res
        cy = gy0 + (np.arange(ny) + 0.5) * res
        gx, gy = np.meshgrid(cx, cy)
        p = self.predict_proba(np.column_stack([gx.ravel(), gy.ravel()])).reshape(ny, nx)
        return GridProbability(p, (float(gx0), float(gy0)), res)


def _rays(scan: Scan) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's origin ``[d]`` (its mount on the pose mean) and the unit direction
    ``[n, d]`` of each beam of ``scan``, in the world."""
    origin = beam_points(scan.pose, scan.mount, 0.0, np.zeros_like(scan.bearings[:1]))[0]
    if scan.dim == 2:
        angle = scan.pose[2] + scan.mount[2] + scan.bearings
        return origin, np.column_stack([np.cos(angle), np.sin(angle)])
    return origin, beam_points(scan.pose, scan.mount, 1.0, scan.bearings) - origin


def _lift(p: np.ndarray, z: float) -> np.ndarray:
    return np.column_stack([p, np.full(p.shape[0], z)])


def _insert_scan(
    octomap: Any,
    tree: Any,
    origin: np.ndarray,
    hits: np.ndarray,
    no_ret_dir: np.ndarray,
    free_length: float,
) -> int:
    """Insert one scan: hit points ``[H, 3]`` and no-return directions ``[F, 3]`` from the sensor
    at ``origin [3]``. Returns 1 when the scratch-tree path was taken, else 0."""
    if no_ret_dir.shape[0] == 0 or free_length <= 0.0:  # only hits matter
        if hits.shape[0]:
            tree.insertPointCloud(hits, origin, -1.0, True, False)
        return 0
    # no-return readings as points beyond free_length, truncated there by octomap's maxrange
    far = origin + (2.0 * free_length + 1.0) * no_ret_dir
    # the wheel passes float32 coordinates: compare the hit lengths it will see
    h32 = hits.astype(np.float32).astype(float) - origin.astype(np.float32)
    if h32.shape[0] == 0 or np.sqrt((h32**2).sum(axis=1)).max() <= free_length * (
        1.0 - _MAXRANGE_MARGIN
    ):
        tree.insertPointCloud(np.vstack([hits, far]), origin, free_length, True, False)
        return 0
    # hits beyond free_length: build the scan's update in a scratch tree, hits whole and
    # no-returns truncated; the sign of a scratch voxel says occupied (a hit ended there, hit
    # log-odds outweighs a miss) or free (missed once or twice)
    scratch = octomap.OcTree(tree.getResolution())
    scratch.setProbHit(0.9)
    scratch.setProbMiss(0.4)
    scratch.insertPointCloud(hits, origin, -1.0, True, False)
    scratch.insertPointCloud(far, origin, free_length, True, False)
    occupied, free = [], []
    for leaf in scratch.begin_leafs():  # lazy insertion never prunes: all at full depth
        (occupied if leaf.getValue() > 0.0 else free).append(
            (leaf.getX(), leaf.getY(), leaf.getZ())
        )
    if free:
        tree.updateNodes(free, False, True)
    if occupied:
        tree.updateNodes(occupied, True, True)
    return 1
