"""BGKOctoMap as a baseline: Bayesian generalised kernel inference of occupancy (Doherty,
Shan, Wang & Englot 2019; la3dm's ``BGKOctoMap``), in 2-D or 3-D.

The method, as la3dm implements it:

* each scan's points are downsampled on a voxel grid of ``ds_resolution`` (the centroid of the
  points in each voxel, as PCL's ``VoxelGrid``); each kept point within the sensor's
  ``max_range`` is a hit (``y = 1``), and points beyond it are dropped, rays and all (la3dm's
  ``get_training_data``; no-return readings give nothing either);
* free points (``y = 0``) are laid along every hit's ray: the sensor's origin, then every
  ``free_resolution`` short of the hit, and one ``free_resolution`` short of it; the scan's free
  points are downsampled on the same voxel grid;
* each voxel of the map holds Beta pseudo-counts ``alpha = prior_a + sum_i k(d_i) y_i`` and
  ``beta = prior_b + sum_i k(d_i) (1 - y_i)`` over the training points ``i`` at distance
  ``d_i`` from the voxel's centre, with the sparse kernel of Melkumyan & Ramos (2009),
  ``k(d) = sf2 ((2 + cos(2 pi d / ell)) (1 - d / ell) / 3 + sin(2 pi d / ell) / (2 pi))`` for
  ``d < ell``, else 0;
* its occupancy probability is the Beta mean ``alpha / (alpha + beta)``: 0.5 where no point is
  within ``ell`` (as la3dm's unknown voxels).

la3dm's defaults (``bgkoctomap.yaml``): ``ell`` 0.2, ``sf2`` 1, ``free_resolution`` 0.5,
``ds_resolution`` 0.1, priors 0.001, thresholds 0.3 / 0.7. Counts add up scan by scan, so the
batch sum here is its sequential update. Queries are answered at the centre of the voxel (of
``resolution``) that holds each point, as a voxel map answers.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import numpy as np
from scipy.spatial import cKDTree

from gpom.core.geometry import beam_points
from gpom.core.scan import Scan
from gpom.errors import InputError, NotFittedError

__all__ = ["BGKBaseline", "free_points", "sparse_kernel"]

_PAIRS = 5_000_000  # kernel pairs (voxel, training point) held at once


def sparse_kernel(d: np.ndarray, ell: float, sf2: float = 1.0) -> np.ndarray:
    """Melkumyan & Ramos' sparse kernel at distances ``d`` (0 at and beyond ``ell``)."""
    r = np.asarray(d, dtype=float) / ell
    two_pi_r = 2.0 * np.pi * r
    k = sf2 * ((2.0 + np.cos(two_pi_r)) * (1.0 - r) / 3.0 + np.sin(two_pi_r) / (2.0 * np.pi))
    return np.where(r < 1.0, k, 0.0)


def _downsample(points: np.ndarray, size: float) -> np.ndarray:
    """The centroid of the points in each voxel of side ``size`` (PCL's ``VoxelGrid``)."""
    if len(points) == 0 or size <= 0:
        return points
    cell = np.floor(points / size).astype(np.int64)
    _, inverse, counts = np.unique(cell, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    sums = np.stack([np.bincount(inverse, points[:, k]) for k in range(points.shape[1])], 1)
    return sums / counts[:, None]


def free_points(
    hits: np.ndarray, origins: np.ndarray, free_resolution: float
) -> tuple[np.ndarray, np.ndarray]:
    """The free points along the rays ``origins [N, d] -> hits [N, d]``, origins excluded: every
    ``free_resolution`` from the origin while short of the hit, and one ``free_resolution`` short
    of it (la3dm's and S-BKI's ``beam_sample``). Returns the points ``[F, d]`` and the ray of each
    ``[F]``."""
    ray = hits - origins
    length = np.linalg.norm(ray, axis=1)
    unit = ray / np.where(length > 0, length, 1.0)[:, None]
    fr = float(free_resolution)
    n = np.maximum(np.ceil(length / fr).astype(np.int64) - 1, 0)
    beam = np.repeat(np.arange(len(length)), n)
    step = (np.arange(beam.size) - np.repeat(np.cumsum(n) - n, n) + 1) * fr
    last = np.flatnonzero(length > fr)
    beam = np.concatenate([beam, last])
    step = np.concatenate([step, length[last] - fr])
    return origins[beam] + unit[beam] * step[:, None], beam


class BGKBaseline:
    """Bayesian generalised kernel occupancy map (la3dm's BGKOctoMap); see the module notes.

    Parameters
    ----------
    resolution : voxel (cell) size of the answers [m].
    ell, sf2 : the sparse kernel's support [m] and scale.
    free_resolution : spacing of the free points along each ray [m].
    ds_resolution : the scans' downsampling voxel [m] (0: none).
    prior_a, prior_b : Beta prior pseudo-counts of occupied and free.
    """

    def __init__(
        self,
        resolution: float = 0.1,
        ell: float = 0.2,
        sf2: float = 1.0,
        free_resolution: float = 0.5,
        ds_resolution: float = 0.1,
        prior_a: float = 0.001,
        prior_b: float = 0.001,
    ) -> None:
        self.resolution = resolution
        self.ell = ell
        self.sf2 = sf2
        self.free_resolution = free_resolution
        self.ds_resolution = ds_resolution
        self.prior_a = prior_a
        self.prior_b = prior_b

    def _check_params(self) -> None:
        for name in ("resolution", "ell", "sf2", "free_resolution", "prior_a", "prior_b"):
            if not getattr(self, name) > 0:
                raise InputError(f"BGKBaseline.{name}: must be > 0, got {getattr(self, name)}")
        if not self.ds_resolution >= 0:
            raise InputError(f"BGKBaseline.ds_resolution: must be >= 0, got {self.ds_resolution}")

    def training_points(self, scans: Sequence[Scan]) -> tuple[np.ndarray, np.ndarray]:
        """The training points ``[N, d]`` of ``scans`` and their labels ``[N]`` (1 hit, 0
        free), as the module notes lay them."""
        points, labels = [], []
        for i, scan in enumerate(scans):
            if not isinstance(scan, Scan):
                raise InputError(f"scans[{i}]: expected a Scan, got {type(scan).__name__}")
            hit = scan.hit_mask()
            origin = beam_points(scan.pose, scan.mount, 0.0, np.zeros_like(scan.bearings[:1]))[0]
            ends = beam_points(scan.pose, scan.mount, scan.ranges[hit], scan.bearings[hit])
            ends = _downsample(ends, self.ds_resolution)
            ray = ends - origin
            length = np.linalg.norm(ray, axis=1)
            keep = (length <= scan.sensor.max_range) & (length > 0)
            ends = ends[keep]
            along, _ = free_points(ends, np.broadcast_to(origin, ends.shape), self.free_resolution)
            free = np.vstack([origin[None], along])
            free = _downsample(free, self.ds_resolution)
            points += [ends, free]
            labels += [np.ones(len(ends)), np.zeros(len(free))]
        if not points:
            raise InputError("scans: need at least one scan")
        return np.concatenate(points), np.concatenate(labels)

    def fit(self, scans: Sequence[Scan]) -> BGKBaseline:
        """Lay the training points of ``scans`` (see :meth:`training_points`)."""
        self._check_params()
        scans = list(scans)
        if not scans:
            raise InputError("scans: need at least one scan")
        X, y = self.training_points(scans)
        self.dim_ = int(X.shape[1])
        self.tree_ = cKDTree(X)
        self.y_ = y
        self.n_scans_ = len(scans)
        return self

    def counts(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Beta pseudo-counts ``alpha, beta [M]`` of the voxels holding ``points [M, d]``."""
        if not hasattr(self, "tree_"):
            raise NotFittedError("BGKBaseline: call fit(scans) first")
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != self.dim_:
            raise InputError(f"points: expected shape [M, {self.dim_}], got {pts.shape}")
        res = float(self.resolution)
        voxel = np.floor(pts / res).astype(np.int64)
        cells, inverse = np.unique(voxel, axis=0, return_inverse=True)
        centres = (cells + 0.5) * res
        occupied, total = np.zeros(len(cells)), np.zeros(len(cells))
        # bounded memory: chunks of voxels with at most _PAIRS kernel pairs held at once
        reach = self.tree_.query_ball_point(centres, self.ell, return_length=True)
        edges, lo, held = [0], 0, 0
        for k, n in enumerate(reach.tolist()):
            if held + n > _PAIRS and k > lo:
                edges.append(k)
                lo, held = k, 0
            held += n
        edges.append(len(cells))
        for lo, hi in pairwise(edges):
            part = centres[lo:hi]
            pairs = cKDTree(part).sparse_distance_matrix(
                self.tree_, self.ell, output_type="coo_matrix"
            )
            w = sparse_kernel(pairs.data, self.ell, self.sf2)
            n = len(part)
            occupied[lo:hi] = np.bincount(pairs.row, weights=w * self.y_[pairs.col], minlength=n)
            total[lo:hi] = np.bincount(pairs.row, weights=w, minlength=n)
        inverse = inverse.ravel()
        alpha = self.prior_a + occupied[inverse]
        beta = self.prior_b + (total - occupied)[inverse]
        return alpha, beta

    def predict_proba(self, points: np.ndarray) -> np.ndarray:
        """Occupancy probability ``[M]`` (the Beta mean) of the voxels holding ``points``."""
        alpha, beta = self.counts(points)
        return alpha / (alpha + beta)

    def predict_variance(self, points: np.ndarray) -> np.ndarray:
        """The Beta variance ``[M]`` of each voxel's occupancy (la3dm's ``var_thresh`` test)."""
        alpha, beta = self.counts(points)
        s = alpha + beta
        return alpha * beta / (s * s * (s + 1.0))
