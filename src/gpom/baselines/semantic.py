"""Semantic baselines: the counting sensor model (S-CSM) and Bayesian spatial kernel inference
(S-BKI; Gan, Zhang, Grizzle, Eustice & Ghaffari, RA-L 2020), in 2-D or 3-D.

Both maps hold, at every voxel of ``resolution``, a Dirichlet over ``K + 1`` categories:
category 0 is free space and category ``k >= 1`` the ``k``-th class of ``classes_`` (the classes
sorted, or in the order given as ``classes``). The Dirichlet's concentrations are

* S-CSM: ``alpha_k = prior + n_k``, ``n_k`` the training points of category ``k`` that fall in the
  voxel;
* S-BKI: ``alpha_k = prior + sum_i k(d_i) [y_i = k]`` over the training points ``i`` at distance
  ``d_i`` from the voxel's centre, with the sparse kernel of Melkumyan & Ramos (2009),
  ``k(d) = sf2 ((2 + cos(2 pi d / ell)) (1 - d / ell) / 3 + sin(2 pi d / ell) / (2 pi))`` for
  ``d < ell``, else 0 (:func:`gpom.baselines.bgk.sparse_kernel`).

A voxel's probabilities are the Dirichlet mean ``alpha / sum(alpha)``, its variances
``alpha_k (a0 - alpha_k) / (a0^2 (a0 + 1))`` with ``a0 = sum(alpha)``; a voxel no training point
reaches keeps the prior: ``1 / (K + 1)`` for every category. Queries are answered at the voxel
(of ``resolution``) that holds each point, as a voxel map answers.

The training points, as S-BKI's reference implementation lays them (``get_training_data``):

* every hit (a labelled point) within ``max_range`` of its sensor origin is a training point of
  its class; hits beyond it are dropped, rays and all;
* free points (category 0) lie along every kept hit's ray: the sensor origin (once a scan: the
  hits sharing one origin are a scan), then every ``free_resolution`` short of the hit, and one
  ``free_resolution`` short of it (as :class:`gpom.baselines.bgk.BGKBaseline`);
* with ``ds_resolution > 0`` each scan's hits and its free points are downsampled on a voxel grid
  of that size (PCL's ``VoxelGrid``): the centroid of each voxel's points, the hits' label the
  most frequent one among them (ties to the first in ``classes_``). 0 (the default, as the
  reference's SemanticKITTI setting) keeps every point.

Counts add up scan by scan in the reference, so the batch sum here is its sequential update.
Defaults: S-BKI's (``semantic_bki.yaml``): ``ell`` 0.3, ``sf2`` 10, ``prior`` 0.001 a category,
``resolution`` 0.1; ``free_resolution`` 0.5 (la3dm's and the reference's simulated data).

Where gpom differs from the reference's code: its counting sensor model adds each training point
to every voxel of the point's octree block (a cube of ``2^(block_depth - 1)`` voxels a side),
gpom's to the point's own voxel, as the model is defined; and without downsampling the reference
keeps the sensor origin once per ray, gpom once per scan (as downsampling merges the copies).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Self

import numpy as np
from scipy.spatial import cKDTree

from gpom.baselines.bgk import free_points, sparse_kernel
from gpom.errors import InputError, NotFittedError

__all__ = ["CHUNK_PAIRS", "SemanticBKIBaseline", "SemanticCSMBaseline"]

CHUNK_PAIRS = 4_000_000
"""Kernel pairs (voxel, training point) :class:`SemanticBKIBaseline` holds at once (memory)."""


# -- voxels and groups --------------------------------------------------------------------
def _pack(cells: np.ndarray) -> np.ndarray:
    """One ``int64`` key per row of integer voxel indices ``[N, d]`` (``d`` <= 3)."""
    d = cells.shape[1]
    bits = 63 // d
    half = 1 << (bits - 1)
    if len(cells) and (cells.min() < -half or cells.max() >= half):
        raise InputError(f"points: span more than 2^{bits} voxels along an axis")
    key = np.zeros(len(cells), dtype=np.int64)
    for k in range(d):
        key |= (cells[:, k] + half) << (bits * k)
    return key


def _group(*columns: np.ndarray) -> tuple[np.ndarray, int]:
    """Group ids ``[N]`` (``0 .. G - 1``, in the rows' lexicographic order) of the equal rows of
    the integer ``columns``, and ``G``."""
    n = len(columns[0])
    if n == 0:
        return np.zeros(0, dtype=np.int64), 0
    order = np.lexsort(columns[::-1])
    new = np.zeros(n, dtype=bool)
    new[0] = True
    for c in columns:
        s = c[order]
        new[1:] |= s[1:] != s[:-1]
    ids = np.empty(n, dtype=np.int64)
    ids[order] = np.cumsum(new) - 1
    return ids, int(new.sum())


def _centroids(points: np.ndarray, ids: np.ndarray, n: int) -> np.ndarray:
    counts = np.bincount(ids, minlength=n)
    sums = np.stack([np.bincount(ids, points[:, k], minlength=n) for k in range(points.shape[1])])
    return sums.T / counts[:, None]


def _downsample(
    points: np.ndarray, scan: np.ndarray, size: float, category: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Each scan's points on a voxel grid of side ``size``: the centroid of each voxel's points
    and, given ``category``, the most frequent one (ties to the lowest)."""
    cells = np.floor(points / size).astype(np.int64)
    ids, n = _group(scan, *cells.T)
    centres = _centroids(points, ids, n)
    if category is None:
        return centres, None
    pair, m = _group(ids, category)
    votes = np.bincount(pair, minlength=m)
    voxel = np.zeros(m, dtype=np.int64)
    voxel[pair] = ids
    cat = np.zeros(m, dtype=np.int64)
    cat[pair] = category
    # per voxel: most votes first, then the lowest category
    order = np.lexsort((cat, -votes, voxel))
    first = np.ones(m, dtype=bool)
    first[1:] = voxel[order][1:] != voxel[order][:-1]
    return centres, cat[order][first]


# -- the shared Dirichlet map ---------------------------------------------------------------
class _DirichletMap:
    """What S-CSM and S-BKI share: the training points, the classes, the Dirichlet's answers."""

    _name = "SemanticMap"

    def __init__(
        self,
        resolution: float,
        free_resolution: float,
        ds_resolution: float,
        max_range: float | None,
        prior: float,
        classes: Sequence[Any] | None,
    ) -> None:
        self.resolution = resolution
        self.free_resolution = free_resolution
        self.ds_resolution = ds_resolution
        self.max_range = max_range
        self.prior = prior
        self.classes = classes

    # parameters and inputs
    def _positive(self) -> tuple[str, ...]:
        return ("resolution", "free_resolution", "prior")

    def _check_params(self) -> None:
        for name in self._positive():
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"{self._name}.{name}: must be > 0, got {value}")
        if not (np.isfinite(self.ds_resolution) and self.ds_resolution >= 0):
            raise InputError(f"{self._name}.ds_resolution: must be >= 0, got {self.ds_resolution}")
        if self.max_range is not None and not self.max_range > 0:
            raise InputError(f"{self._name}.max_range: must be > 0 or None, got {self.max_range}")

    def _points(self, points: np.ndarray, name: str, dim: int | None = None) -> np.ndarray:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3) or (dim is not None and pts.shape[1] != dim):
            want = f"[N, {dim}]" if dim is not None else "[N, 2] or [N, 3]"
            raise InputError(f"{name}: expected shape {want}, got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise InputError(f"{name}: contains NaN or inf")
        return pts

    def _classes_of(self, labels: np.ndarray) -> np.ndarray:
        if self.classes is None:
            return np.unique(labels)
        classes = np.asarray(self.classes).ravel()
        if len(np.unique(classes)) != len(classes):
            raise InputError(f"{self._name}.classes: has repeated classes")
        return classes

    @staticmethod
    def _encode(classes: np.ndarray, labels: np.ndarray, name: str) -> np.ndarray:
        """Category indices ``1 .. K`` of ``labels`` (``classes[k - 1]`` is category ``k``)."""
        order = np.argsort(classes, kind="stable")
        ranked = classes[order]
        pos = np.clip(np.searchsorted(ranked, labels), 0, max(len(ranked) - 1, 0))
        known = ranked[pos] == labels if len(ranked) else np.zeros(len(labels), dtype=bool)
        if not np.all(known):
            raise InputError(
                f"{name}: labels not among the classes: {np.unique(labels[~known])[:5]}"
            )
        return order[pos].astype(np.int64) + 1

    def training_points(
        self,
        points: np.ndarray,
        labels: np.ndarray,
        origins: np.ndarray | None = None,
        free: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The training points ``[N, d]`` and their categories ``[N]`` (0 free, ``k`` the
        ``k``-th class), laid as the module notes say.

        Parameters
        ----------
        points : the hits ``[H, d]``, ``d`` 2 or 3.
        labels : the class of each hit ``[H]`` (any values numpy sorts: integers, strings).
        origins : the sensor origin of every hit ``[H, d]``, or one for all ``[d]``: free points
            are laid along the rays, hits beyond ``max_range`` dropped, and with
            ``ds_resolution`` each scan (the hits sharing an origin) downsampled. ``None``: the
            hits are training points as they are.
        free : free training points ``[F, d]`` taken as they are, beside any laid along rays.
        """
        self._check_params()
        hits = self._points(points, "points")
        dim = hits.shape[1]
        lab = np.asarray(labels).ravel()
        if lab.shape != (len(hits),):
            raise InputError(f"labels: expected {len(hits)} labels like points, got {lab.size}")
        cat = self._encode(self._classes_of(lab), lab, "labels")
        X, y = [], []
        if origins is not None:
            org = np.asarray(origins, dtype=float)
            if org.shape == (dim,):
                org = np.broadcast_to(org, hits.shape)
            if org.shape != hits.shape or not np.all(np.isfinite(org)):
                raise InputError(f"origins: expected finite [{dim}] or {list(hits.shape)}")
            if self.max_range is not None:
                keep = np.linalg.norm(hits - org, axis=1) <= self.max_range
                hits, cat, org = hits[keep], cat[keep], org[keep]
            scan_origins, scan = np.unique(org, axis=0, return_inverse=True)
            scan = scan.ravel()
            along, ray = free_points(hits, org, self.free_resolution)
            free_pts = np.vstack([scan_origins, along])
            free_scan = np.concatenate([np.arange(len(scan_origins)), scan[ray]])
            if self.ds_resolution > 0 and len(hits):
                hits, cat = _downsample(hits, scan, self.ds_resolution, cat)
                free_pts, _ = _downsample(free_pts, free_scan, self.ds_resolution)
            X.append(free_pts)
            y.append(np.zeros(len(free_pts), dtype=np.int64))
        X.append(hits)
        y.append(cat)
        if free is not None:
            f = self._points(free, "free", dim)
            X.append(f)
            y.append(np.zeros(len(f), dtype=np.int64))
        return np.vstack(X), np.concatenate(y)

    def fit(
        self,
        points: np.ndarray,
        labels: np.ndarray,
        origins: np.ndarray | None = None,
        free: np.ndarray | None = None,
    ) -> Self:
        """Fit the map to labelled hits (and their rays, or free points): the arguments of
        :meth:`training_points`. Sets ``classes_`` (``[K]``), ``dim_`` and ``n_training_``."""
        self._check_params()
        X, y = self.training_points(points, labels, origins, free)
        if len(X) == 0:
            raise InputError("points: no training points (none within max_range?)")
        self.classes_ = self._classes_of(np.asarray(labels).ravel())
        self.dim_ = int(X.shape[1])
        self.n_training_ = len(X)
        self._learn(X, y)
        return self

    def _learn(self, X: np.ndarray, y: np.ndarray) -> None:
        raise NotImplementedError

    def _voxel_counts(self, cells: np.ndarray) -> np.ndarray:
        """Pseudo-counts ``[V, K + 1]`` (no prior) of the voxels of indices ``cells [V, d]``."""
        raise NotImplementedError

    @property
    def n_categories_(self) -> int:
        """``K + 1``: free and the classes."""
        return len(self.classes_) + 1

    def encode_labels(self, labels: np.ndarray, free_label: Any = None) -> np.ndarray:
        """Category indices ``[M]`` of class ``labels`` (``k`` for ``classes_[k - 1]``), with
        ``free_label`` (if given) 0: ground truth in the terms of :meth:`predict`."""
        self._fitted()
        lab = np.asarray(labels).ravel()
        out = np.zeros(len(lab), dtype=np.int64)
        cls = np.ones(len(lab), dtype=bool) if free_label is None else lab != free_label
        out[cls] = self._encode(self.classes_, lab[cls], "labels")
        return out

    def _fitted(self) -> None:
        if not hasattr(self, "classes_"):
            raise NotFittedError(f"{self._name}: call fit(points, labels, ...) first")

    def counts(self, points: np.ndarray) -> np.ndarray:
        """Dirichlet concentrations ``alpha [M, K + 1]`` (prior included) of the voxels holding
        ``points [M, d]``; column 0 free, column ``k`` the class ``classes_[k - 1]``."""
        self._fitted()
        pts = self._points(points, "points", self.dim_)
        key = _pack(np.floor(pts / self.resolution).astype(np.int64))
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        cells = np.floor(pts[first] / self.resolution).astype(np.int64)
        return self.prior + self._voxel_counts(cells)[inverse.ravel()]

    def predict_proba(self, points: np.ndarray) -> np.ndarray:
        """Category probabilities ``[M, K + 1]`` (the Dirichlet mean; rows sum to 1)."""
        alpha = self.counts(points)
        return alpha / alpha.sum(axis=1, keepdims=True)

    def predict_variance(self, points: np.ndarray) -> np.ndarray:
        """The Dirichlet variance of each category ``[M, K + 1]``,
        ``alpha_k (a0 - alpha_k) / (a0^2 (a0 + 1))``."""
        alpha = self.counts(points)
        a0 = alpha.sum(axis=1, keepdims=True)
        return alpha * (a0 - alpha) / (a0 * a0 * (a0 + 1.0))

    def predict(self, points: np.ndarray) -> np.ndarray:
        """The most probable category ``[M]``: 0 free, ``k >= 1`` the class ``classes_[k - 1]``
        (ties to the lowest index, so a voxel nothing reached, all at the prior, reads 0: tell
        those by :meth:`counts`, all at ``prior``)."""
        return np.argmax(self.counts(points), axis=1)


class SemanticCSMBaseline(_DirichletMap):
    """Semantic counting sensor model (S-CSM): per-voxel Dirichlet counts; see the module notes.

    Parameters
    ----------
    resolution : voxel size [m].
    free_resolution : spacing of the free points along each ray [m].
    ds_resolution : each scan's downsampling voxel [m] (0: none).
    max_range : hits farther from their origin are dropped with their rays (None: none).
    prior : Dirichlet prior pseudo-count of every category.
    classes : the classes, in their category order (None: the labels' classes, sorted).
    """

    _name = "SemanticCSMBaseline"

    def __init__(
        self,
        resolution: float = 0.1,
        free_resolution: float = 0.5,
        ds_resolution: float = 0.0,
        max_range: float | None = None,
        prior: float = 0.001,
        classes: Sequence[Any] | None = None,
    ) -> None:
        super().__init__(resolution, free_resolution, ds_resolution, max_range, prior, classes)

    def _learn(self, X: np.ndarray, y: np.ndarray) -> None:
        key = _pack(np.floor(X / self.resolution).astype(np.int64))
        self.voxels_, inverse = np.unique(key, return_inverse=True)
        k1 = self.n_categories_
        flat = np.bincount(inverse.ravel() * k1 + y, minlength=len(self.voxels_) * k1)
        self.voxel_counts_ = flat.reshape(-1, k1).astype(float)

    def _voxel_counts(self, cells: np.ndarray) -> np.ndarray:
        key = _pack(cells)
        pos = np.clip(np.searchsorted(self.voxels_, key), 0, len(self.voxels_) - 1)
        seen = self.voxels_[pos] == key
        out = np.zeros((len(key), self.n_categories_))
        out[seen] = self.voxel_counts_[pos[seen]]
        return out


class SemanticBKIBaseline(_DirichletMap):
    """Semantic Bayesian kernel inference (S-BKI): kernel-weighted Dirichlet pseudo-counts; see
    the module notes.

    Parameters
    ----------
    resolution : voxel size [m]; queries are answered at the voxels' centres.
    ell, sf2 : the sparse kernel's support [m] and scale.
    free_resolution : spacing of the free points along each ray [m].
    ds_resolution : each scan's downsampling voxel [m] (0: none).
    max_range : hits farther from their origin are dropped with their rays (None: none).
    prior : Dirichlet prior pseudo-count of every category.
    classes : the classes, in their category order (None: the labels' classes, sorted).
    chunk_pairs : (voxel, training point) pairs held at once; bounds memory, never the result.
    """

    _name = "SemanticBKIBaseline"

    def __init__(
        self,
        resolution: float = 0.1,
        ell: float = 0.3,
        sf2: float = 10.0,
        free_resolution: float = 0.5,
        ds_resolution: float = 0.0,
        max_range: float | None = None,
        prior: float = 0.001,
        classes: Sequence[Any] | None = None,
        chunk_pairs: int = CHUNK_PAIRS,
    ) -> None:
        super().__init__(resolution, free_resolution, ds_resolution, max_range, prior, classes)
        self.ell = ell
        self.sf2 = sf2
        self.chunk_pairs = chunk_pairs

    def _positive(self) -> tuple[str, ...]:
        return (*super()._positive(), "ell", "sf2", "chunk_pairs")

    def _learn(self, X: np.ndarray, y: np.ndarray) -> None:
        self.tree_ = cKDTree(X)
        self.y_ = y

    def _voxel_counts(self, cells: np.ndarray) -> np.ndarray:
        k1 = self.n_categories_
        out = np.zeros((len(cells), k1))
        centres = (cells + 0.5) * self.resolution
        reach = self.tree_.query_ball_point(centres, self.ell, return_length=True)
        near = np.flatnonzero(reach > 0)  # voxels no point reaches keep the prior
        cum = np.cumsum(reach[near])
        lo, limit = 0, int(self.chunk_pairs)
        while lo < len(near):
            held = cum[lo - 1] if lo else 0
            hi = max(int(np.searchsorted(cum, held + limit, side="right")), lo + 1)
            part = near[lo:hi]
            pairs = cKDTree(centres[part]).sparse_distance_matrix(
                self.tree_, self.ell, output_type="coo_matrix"
            )
            w = sparse_kernel(pairs.data, self.ell, self.sf2)
            at = pairs.row.astype(np.int64) * k1 + self.y_[pairs.col]
            flat = np.bincount(at, w, minlength=len(part) * k1)
            out[part] = flat.reshape(-1, k1)
            lo = hi
        return out
