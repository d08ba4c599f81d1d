"""OctoMap as a baseline: what users would pick instead of gpom (needs ``gpom[octomap]``).

`OctoMap <https://octomap.github.io>`_ (Hornung et al., 2013) is the usual probabilistic
occupancy map of robotics: an octree of voxels, each holding a clamped log-odds occupancy,
updated by ray casting from the sensor to each measured end point. It is 3-D; here it runs
through the ``octomap-python`` wheel (import name ``octomap``) on one layer of voxels.

How a planar scan goes in: every point lies in the plane ``z = resolution / 2``, the middle of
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

from gpom.baseline import GridProbability
from gpom.errors import GpomError, InputError, NotFittedError
from gpom.geometry import beam_points
from gpom.scan import Scan

__all__ = ["OCTOMAP_MISSING", "OctoMapBaseline", "OctoMapMissingError"]

logger = logging.getLogger(__name__)

OCTOMAP_MISSING = "OctoMap baseline needs the optional extra: pip install 'gpom[octomap]'"

#: OctoMap keys are 16 bit: voxel indices ``floor(x / resolution)`` in ``[-2**15, 2**15)``.
_KEY_HALF = 1 << 15
#: A hit this close to ``free_length`` (relative) takes the exact, slower path (float32 norms).
_MAXRANGE_MARGIN = 1e-5


class OctoMapMissingError(GpomError, ImportError):
    """The optional ``octomap-python`` package is not installed."""


def _import_octomap() -> Any:
    try:
        import octomap
    except ImportError as exc:
        raise OctoMapMissingError(OCTOMAP_MISSING) from exc
    return octomap


class OctoMapBaseline:
    """OctoMap occupancy octree built from planar scans, queried on the scan plane.

    Same interface as :class:`gpom.baseline.OccupancyGridMap`: ``fit(scans, bounds=None)``, then
    ``predict_proba(points [M, 2]) -> [M]`` (0.5 where no voxel was observed). The defaults are
    OctoMap's (``OccupancyOcTreeBase``; octomap_server's ``sensor_model/min``/``max`` are 0.12
    and 0.97).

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
    z_ : height of the scan plane [m].
    bounds_ : ``(x0, y0, x1, y1)``: the ``bounds`` given, else the box holding every sensor
        position and beam end, snapped outwards to the resolution; 0.5 outside.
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
        bounds: tuple[float, float, float, float] | None = None,
    ) -> OctoMapBaseline:
        """Insert ``scans`` into a fresh octree, one point cloud per scan.

        Parameters
        ----------
        scans : the scans (their pose means are used).
        bounds : ``(x0, y0, x1, y1)`` of the map; predictions outside are 0.5. Whole beams are
            inserted (the octree is unbounded; OctoMap's own bounding box would drop beams
            ending outside it). Default: the box of the data, snapped outwards.

        Returns
        -------
        self
        """
        octomap = _import_octomap()
        res = self._check_params()
        scans = list(scans)
        if not scans:
            raise InputError("scans: need at least one scan")
        for i, scan in enumerate(scans):
            if not isinstance(scan, Scan):
                raise InputError(f"scans[{i}]: expected a Scan, got {type(scan)}")
        if bounds is not None:
            x0, y0, x1, y1 = (float(b) for b in bounds)
            if not (np.isfinite([x0, y0, x1, y1]).all() and x1 > x0 and y1 > y0):
                raise InputError(f"bounds: need finite x0 < x1 and y0 < y1, got {bounds}")

        z = 0.5 * res
        tree = octomap.OcTree(res)
        tree.setProbHit(float(self.prob_hit))
        tree.setProbMiss(float(self.prob_miss))
        tree.setClampingThresMin(float(self.clamping_thres_min))
        tree.setClampingThresMax(float(self.clamping_thres_max))

        n_hits = n_max_range = n_invalid = n_scratch = 0
        lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
        for scan in scans:
            valid = scan.valid_mask()
            hit = scan.hit_mask()
            no_ret = valid & ~hit
            n_invalid += int(valid.size - valid.sum())
            n_hits += int(hit.sum())
            n_max_range += int(no_ret.sum())
            mount = np.asarray(scan.sensor.mount)
            origin = beam_points(scan.pose, mount, 0.0, 0.0)
            angle = scan.pose[2] + mount[2] + scan.bearings
            direction = np.column_stack([np.cos(angle), np.sin(angle)])
            hits = origin + scan.ranges[hit, None] * direction[hit]
            free_length = scan.sensor.free_length
            no_ret_dir = direction[no_ret]
            ends = np.vstack([origin, hits, origin + free_length * no_ret_dir])
            lo, hi = np.minimum(lo, ends.min(axis=0)), np.maximum(hi, ends.max(axis=0))
            n_scratch += _insert_scan(octomap, tree, origin, hits, no_ret_dir, free_length, z)
        tree.updateInnerOccupancy()  # insertion ran with lazy_eval

        if bounds is None:
            x0, y0 = np.floor(lo / res) * res
            x1, y1 = (np.floor(hi / res) + 1.0) * res
        self.tree_ = tree
        self.z_ = z
        self.bounds_ = (float(x0), float(y0), float(x1), float(y1))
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
        """Log-odds of the voxel at each of ``points [M, 2]`` (on the scan plane) -> ``[M]``;
        0 where no voxel exists and outside ``bounds_``."""
        self._check_fitted()
        octomap = _import_octomap()
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise InputError(f"points: expected shape [N, 2], got {pts.shape}")
        res = float(self.resolution)
        x0, y0, x1, y1 = self.bounds_
        with np.errstate(invalid="ignore"):
            ix = np.floor(pts[:, 0] / res)
            iy = np.floor(pts[:, 1] / res)
            inside = (
                (pts[:, 0] >= x0)
                & (pts[:, 0] < x1)
                & (pts[:, 1] >= y0)
                & (pts[:, 1] < y1)
                & (np.abs(ix + 0.5) < _KEY_HALF)  # in the tree's key range (and not NaN)
                & (np.abs(iy + 0.5) < _KEY_HALF)
            )
        out = np.zeros(pts.shape[0])
        if not inside.any():
            return out
        # one search per distinct voxel, at its centre
        key = (ix[inside].astype(np.int64) + _KEY_HALF) << 16 | (
            iy[inside].astype(np.int64) + _KEY_HALF
        )
        voxels, inverse = np.unique(key, return_inverse=True)
        cx = ((voxels >> 16) - _KEY_HALF + 0.5) * res
        cy = ((voxels & 0xFFFF) - _KEY_HALF + 0.5) * res
        values = np.zeros(voxels.size)
        search, z, missing = self.tree_.search, self.z_, octomap.NullPointerException
        for j, (x, y) in enumerate(zip(cx.tolist(), cy.tolist(), strict=True)):
            try:
                values[j] = search((x, y, z)).getLogOdds()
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
        resolution)``, row 0 at the lowest y."""
        self._check_fitted()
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


def _insert_scan(
    octomap: Any,
    tree: Any,
    origin: np.ndarray,
    hits: np.ndarray,
    no_ret_dir: np.ndarray,
    free_length: float,
    z: float,
) -> int:
    """Insert one scan: hit points ``[H, 2]`` and no-return directions ``[F, 2]`` from the sensor
    at ``origin [2]``. Returns 1 when the scratch-tree path was taken, else 0."""
    o3 = np.array([origin[0], origin[1], z])

    def lift(p: np.ndarray) -> np.ndarray:
        return np.column_stack([p, np.full(p.shape[0], z)])

    if no_ret_dir.shape[0] == 0 or free_length <= 0.0:  # only hits matter
        if hits.shape[0]:
            tree.insertPointCloud(lift(hits), o3, -1.0, True, False)
        return 0
    # no-return readings as points beyond free_length, truncated there by octomap's maxrange
    far = origin + (2.0 * free_length + 1.0) * no_ret_dir
    # the wheel passes float32 coordinates: compare the hit lengths it will see
    h32 = hits.astype(np.float32).astype(float) - origin.astype(np.float32)
    if h32.shape[0] == 0 or np.hypot(h32[:, 0], h32[:, 1]).max() <= free_length * (
        1.0 - _MAXRANGE_MARGIN
    ):
        tree.insertPointCloud(lift(np.vstack([hits, far])), o3, free_length, True, False)
        return 0
    # hits beyond free_length: build the scan's update in a scratch tree, hits whole and
    # no-returns truncated; the sign of a scratch voxel says occupied (a hit ended there, hit
    # log-odds outweighs a miss) or free (missed once or twice)
    scratch = octomap.OcTree(tree.getResolution())
    scratch.setProbHit(0.9)
    scratch.setProbMiss(0.4)
    scratch.insertPointCloud(lift(hits), o3, -1.0, True, False)
    scratch.insertPointCloud(lift(far), o3, free_length, True, False)
    occupied, free = [], []
    for leaf in scratch.begin_leafs():  # one layer of voxels: never pruned, all at full depth
        (occupied if leaf.getValue() > 0.0 else free).append((leaf.getX(), leaf.getY(), z))
    if free:
        tree.updateNodes(free, False, True)
    if occupied:
        tree.updateNodes(occupied, True, True)
    return 1
