"""Semantic GP maps: at any point, the probability of free space and of each class, with their
variances, from scans whose beams carry class labels (``Scan.labels``, or a segmentation
network's ``Scan.label_probabilities``).

The model factors the joint as ``P(k | x) = P(occupied | x) P(k | occupied, x)``:

* ``P(occupied | x)`` is a fitted :class:`~gpom.core.mapper.GPOccupancyMap`, unchanged (its PLSC,
  its calibration, its inputs' uncertainty);
* ``P(k | occupied, x)`` comes from a *class GP*: a multi-output GP regression on the hits'
  label vectors (one-hot, or the network's probabilities), centred on the class prior ``pi``
  (the labels' frequencies). Each hit is a Gaussian input, its beam's end point through the
  unscented transform of the pose, range and bearing noise (as the occupancy map's hits), and
  the hits of each voxel of the occupancy map's merge lattice are merged into one point that
  carries their mean label vector and their count (:func:`hit_labels`, :func:`merge_hits`). The
  class GP shares the occupancy map's kernel shape (its fitted ``kernel_``: length scale and
  bias), its expected kernel over the inputs, its tiles and their blending; only the signal
  variance and the noise are its own, learnt by the marginal likelihood of every output on a
  few windows of hits (:func:`class_hyperparameters`). One Cholesky factor per tile (or split
  part of a tile) serves all ``K`` outputs, and because every label vector sums to 1 the ``K``
  latent means sum to 1 at every point.

The latent means ``m [K]`` and the latent variance ``v`` (one for every output: they share the
kernel and the inputs) become a distribution over the classes through a link, with
``rho = clip(1 - v / v0, 0, 1)`` the share of the prior variance ``v0`` the hits near the point
explain and ``s = rho^gamma``:

* ``"softmax"`` (the default): ``q = (1 - s) pi + s softmax(beta m)``: the prior where no hit
  is near, the class GP's decision, as sharp as ``beta`` says, where they are;
* ``"clip"``: ``q = (1 - s) pi + s ((1 - lam) max(m, 0) / sum(max(m, 0)) + lam pi)``.

Where the class GP explains little (``rho`` below :data:`NEAREST_RHO`) the link's fallback ``pi``
moves, as ``rho`` falls to 0, to the :data:`NEAREST_HITS` nearest hits' mean label vector ``n``
through the same sharpening (``softmax(beta n)``): a cell no beam reached inside a building is
the building's class, not the street's mix (:meth:`SemanticGPMap.predict_nearest_labels`;
``class_proba_from_latent`` without them keeps ``pi``).

``beta`` (or ``lam``) and ``gamma`` are fitted on scans a second class GP did not see (the
occupancy map's calibration folds, :func:`gpom.core.calibration.calibration_folds`; the fit
windows' leave-one-out predictions for fewer than four scans): they minimise the cross-entropy
of the held-out scans' hit labels. Those labels are noisy (a network's), so with ``label_noise``
(the default) the link's ``q`` is the distribution of the *true* class and a held-out label is
drawn from it through the labels' confusion ``C`` (``P(label l | class k) = C[k, l]``),
estimated on the same held-out hits: row ``k`` the mean label vector of the hits the class GP
decides are ``k`` (:data:`CONFUSION_COUNT` of the identity added). The fit minimises the
cross-entropy of ``q C`` (the "forward correction" of learning with noisy labels); without it,
``q`` would say how often the next label is each class, and a map that has seen a wall a
hundred times would still say 85 % wall where the labels are 15 % wrong. ``gamma`` lies in
``(0, 1]``, with a log-normal prior (unit spread) about 1: the fit may trust the class GP
farther from its hits than ``rho`` says, where held-out hits show it right there, and stays at
1 where they cannot tell (``docs/semantic.md``).

Variances: the class probabilities are a moment-matched Dirichlet, mean ``q`` and total
variance the GP's ``K v``, so ``Var[q_k] = q_k (1 - q_k) / (a0 + 1)`` with
``1 / (a0 + 1) = min(1, K v / (1 - sum q^2))``; the occupancy's probability has the variance the
PLSC's probit gives its latent Gaussian (:func:`occupancy_variance`); the two are independent, so
``Var[P(k)] = Var[p q_k]`` and ``Var[P(free)] = Var[p]``.
"""

from __future__ import annotations

import copy
import logging
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import cho_solve
from scipy.spatial import cKDTree
from scipy.special import log_softmax, ndtr, owens_t

from gpom.core.calibration import calibration_folds
from gpom.core.gp import LocalGP, jitter_reported
from gpom.core.map_state import CACHE_BYTES, exponential_keys, point_keys
from gpom.core.mapper import GPOccupancyMap
from gpom.core.quadtree import TileTree, build_tile_tree, child_weights
from gpom.core.scan import Scan
from gpom.core.tiling import VARIANCE_FLOOR, Tiling, unique_indices
from gpom.core.training import TrainingSet, merge_keys
from gpom.core.uncertainty import UnscentedTransform
from gpom.errors import InputError, NotFittedError
from gpom.kernels import Kernel
from gpom.utils.processes import single_blas_thread

__all__ = [
    "CALIBRATION_HITS",
    "CONFUSION_COUNT",
    "GAMMA_BOUNDS",
    "LINKS",
    "NEAREST_HITS",
    "NEAREST_RHO",
    "PRIOR_COUNT",
    "ClassField",
    "HitLabels",
    "SemanticGPMap",
    "class_hyperparameters",
    "class_prior",
    "hit_labels",
    "merge_hits",
    "occupancy_variance",
]

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]

#: The links from the class GP's latent means to class probabilities (module notes).
LINKS = ("softmax", "clip")
#: At most this many held-out hits (merged per voxel) calibrate the link, shared by the folds.
CALIBRATION_HITS = 4000
#: Beams put through the unscented transform at a time (bounds the sigma points' memory).
_BEAM_CHUNK = 100_000
#: Pseudo-count of each class in the class prior: a class the labels never name keeps a
#: probability above 0.
PRIOR_COUNT = 1.0
#: Pseudo-count of the identity in each row of the labels' confusion (a class the map decides at
#: few held-out hits keeps its labels as they are).
CONFUSION_COUNT = 10.0
#: The link's parameters are searched within these bounds: ``beta`` of the softmax, ``lam`` of the
#: clip ...
_BETA_BOUNDS = (1e-2, 1e3)
_LAMBDA_BOUNDS = (1e-6, 1.0)
#: ... and ``gamma``, the power of the data's share ``rho``: at most 1, trusting the class GP at
#: least as far from its hits as its variance says (``docs/semantic.md``: free above 1, the floor
#: plan's fit distrusted it and lost 2.2 points of held-out mIoU).
GAMMA_BOUNDS = (1e-2, 1.0)
#: Where the class GP explains less than this share of its prior variance (``rho``), the link's
#: fallback moves from the class prior to the class of the nearest hits ...
NEAREST_RHO = 0.1
#: ... these many of them (merged hits), their mean label vector (:data:`PRIOR_COUNT` of the
#: prior added) through the link: the inside of a building no beam reached is the building's
#: class, not the street's mix of classes (``docs/semantic.md``).
NEAREST_HITS = 16


# -- the hits and their label vectors -------------------------------------------------------
@dataclass(frozen=True)
class HitLabels:
    """Hits with Gaussian inputs and their label vectors, merged per voxel.

    ``mean [N, d]`` and ``cov [N, d, d]`` of each hit's input, ``labels [N, K]`` its (mean)
    label vector (rows sum to 1), ``weight [N]`` the observations it stands for, ``key [N]`` its
    merge group's identity (:func:`gpom.core.training.merge_keys`; the rows are in key order)
    and ``scan [N]`` its first observation's scan.
    """

    mean: np.ndarray
    cov: np.ndarray
    labels: np.ndarray
    weight: np.ndarray
    key: np.ndarray
    scan: np.ndarray

    def __len__(self) -> int:
        return int(self.weight.size)

    @property
    def dim(self) -> int:
        """The inputs' dimension, 2 or 3."""
        return int(self.mean.shape[1])

    def subset(self, idx: np.ndarray) -> HitLabels:
        """The hits at ``idx`` (indices or a boolean mask)."""
        return HitLabels(
            self.mean[idx],
            self.cov[idx],
            self.labels[idx],
            self.weight[idx],
            self.key[idx],
            self.scan[idx],
        )

    @classmethod
    def empty(cls, dim: int, n_classes: int) -> HitLabels:
        """No hits."""
        return cls(
            np.zeros((0, dim)),
            np.zeros((0, dim, dim)),
            np.zeros((0, n_classes)),
            np.zeros(0),
            np.zeros(0, dtype=np.int64),
            np.zeros(0, dtype=np.int64),
        )


def _encode(classes: np.ndarray, labels: np.ndarray, where: str) -> np.ndarray:
    """Category indices ``0 .. K - 1`` of class ids ``labels`` (``classes[k]`` is ``k``)."""
    order = np.argsort(classes, kind="stable")
    ranked = classes[order]
    pos = np.clip(np.searchsorted(ranked, labels), 0, len(ranked) - 1)
    known = ranked[pos] == labels
    if not np.all(known):
        unknown = np.unique(labels[~known])
        raise InputError(
            f"{where}: label ids {unknown[:10].tolist()} are not among the classes "
            f"{classes.tolist()}"
        )
    return order[pos]


def _scan_label_vectors(scan: Scan, classes: np.ndarray, index: int, probabilities: bool):
    """The beams of ``scan`` that give labelled hits and their label vectors ``[h, K]``."""
    hit = scan.hit_mask()
    k = len(classes)
    if probabilities and scan.label_probabilities is not None:
        p = scan.label_probabilities
        if p.shape[1] != k:
            raise InputError(
                f"scans[{index}]: label_probabilities have {p.shape[1]} columns, the classes "
                f"are {k} ({classes.tolist()})"
            )
        beams = np.flatnonzero(hit)
        return beams, p[beams]
    if scan.labels is None:
        raise InputError(f"scans[{index}]: no labels (Scan.labels and label_probabilities None)")
    beams = np.flatnonzero(hit & (scan.labels >= 0))  # a negative id: a hit nobody labelled
    cat = _encode(classes, scan.labels[beams], f"scans[{index}].labels")
    vectors = np.zeros((beams.size, k))
    vectors[np.arange(beams.size), cat] = 1.0
    return beams, vectors


def merge_hits(
    parts: Sequence[HitLabels], resolution: float | None, anchor: np.ndarray
) -> HitLabels:
    """One set of ``parts``' hits, those of one merge group (one ``key``: a voxel of side
    ``resolution`` on the lattice at ``anchor`` and a band of input spread, as
    :func:`gpom.core.training.merge` groups them) merged into one point: weights add; means,
    covariances and label vectors are weighted means. Merging merged hits again gives what one
    merge of all their members gives. The result is in key order; ``resolution`` None keeps
    every hit (each its own key)."""
    parts = [p for p in parts if len(p)]
    if not parts:
        raise InputError("hits: none to merge")
    hits = HitLabels(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in HitLabels.__dataclass_fields__)
    )
    key = hits.key
    order = np.argsort(key, kind="stable")
    starts = np.ones(len(order), dtype=bool)
    starts[1:] = key[order][1:] != key[order][:-1]
    if resolution is None or starts.all():
        return hits.subset(order)
    group = np.empty(len(order), dtype=np.int64)
    group[order] = np.cumsum(starts) - 1
    first = order[starts]  # each group's first member, groups in key order
    g = len(first)
    w = hits.weight
    total = np.bincount(group, weights=w, minlength=g)

    def average(values: np.ndarray) -> np.ndarray:
        flat = values.reshape(len(values), -1)
        out = np.stack([np.bincount(group, w * flat[:, j], g) for j in range(flat.shape[1])], 1)
        return (out / total[:, None]).reshape((g, *values.shape[1:]))

    # the mean about each group's first member: no cancellation for maps far from the origin
    mean = hits.mean[first] + average(hits.mean - hits.mean[first][group])
    cov = average(hits.cov)
    labels = average(hits.labels)
    labels /= labels.sum(axis=1, keepdims=True)
    return HitLabels(
        mean,
        0.5 * (cov + cov.swapaxes(-1, -2)),
        labels,
        total,
        key[first],
        hits.scan[first],
    )


def hit_labels(
    scans: Sequence[Scan],
    classes: np.ndarray,
    *,
    merge_resolution: float | None,
    anchor: np.ndarray,
    group: np.ndarray | None = None,
    unscented: UnscentedTransform | None = None,
    probabilities: bool = True,
) -> list[HitLabels]:
    """The labelled hits of ``scans``, one :class:`HitLabels` per group of scans (``group
    [n_scans]``: labels 0, 1, ...; default one group), each merged on the lattice of
    ``merge_resolution`` at ``anchor`` (:func:`merge_hits`).

    A hit is a beam that :meth:`~gpom.core.scan.Scan.hit_mask` keeps; its input the beam's end
    point through the unscented transform of the scan's pose, range and bearing noise, as
    :func:`gpom.core.training.training_points` makes the occupancy map's hits; its label vector
    the scan's ``label_probabilities`` row (columns in ``classes`` order; with ``probabilities``,
    where the scan has them), or else the one-hot vector of its label (``classes[k]`` is
    column ``k``; a negative label: an unlabelled hit, left out). Scans are put through the
    transform a chunk at a time and each group merged as it grows: memory is bounded by the
    merged hits.
    """
    scans = list(scans)
    classes = np.asarray(classes)
    n_classes = len(classes)
    group = np.zeros(len(scans), dtype=np.int64) if group is None else np.asarray(group)
    if group.shape != (len(scans),):
        raise InputError(f"group: expected {len(scans)} labels, got shape {group.shape}")
    ut = unscented or UnscentedTransform()
    dim = scans[0].dim if scans else 2
    n_groups = int(group.max()) + 1 if len(group) else 1
    sets: list[list[HitLabels]] = [[] for _ in range(n_groups)]
    held = [0] * n_groups

    def flush(chunk: list[int]) -> None:
        cols: dict[str, list] = {k: [] for k in ("scan", "range", "bearing", "rstd", "bstd")}
        vectors = []
        for i in chunk:
            scan = scans[i]
            beams, v = _scan_label_vectors(scan, classes, i, probabilities)
            cols["scan"].append(np.full(beams.size, i))
            cols["range"].append(scan.ranges[beams])
            cols["bearing"].append(scan.bearings[beams])
            cols["rstd"].append(np.full(beams.size, scan.sensor.range_std))
            cols["bstd"].append(np.full(beams.size, scan.sensor.bearing_std))
            vectors.append(v)
        which = np.concatenate(cols["scan"]).astype(np.int64)
        if which.size == 0:
            return
        local = np.searchsorted(np.asarray(chunk), which)  # the chunk's scan of each hit
        pose = np.stack([scans[i].pose for i in chunk])
        pose_cov = np.stack([scans[i].pose_cov for i in chunk])
        mount = np.stack([scans[i].mount for i in chunk])
        r = np.concatenate(cols["range"])
        mean, cov = ut.transform_beam_points(
            pose,
            pose_cov,
            r,
            np.concatenate(cols["bearing"]),
            np.concatenate(cols["rstd"]),
            np.concatenate(cols["bstd"]),
            np.ones(r.size),
            mount,
            scan=local,
        )
        ones = np.ones(r.size)
        points = TrainingSet(mean, cov, ones, which)
        if merge_resolution is None:
            key = point_keys(points, None, anchor)
        else:
            key = merge_keys(points, merge_resolution, anchor)
        hits = HitLabels(mean, cov, np.concatenate(vectors), ones, key, which)
        for g in np.unique(group[which]):
            part = hits.subset(group[which] == g)
            sets[g].append(merge_hits([part], merge_resolution, anchor))
            held[g] += len(part)
            if held[g] > 4 * _BEAM_CHUNK and len(sets[g]) > 1:  # fold: bounded memory
                sets[g] = [merge_hits(sets[g], merge_resolution, anchor)]
                held[g] = len(sets[g][0])

    chunk: list[int] = []
    beams = 0
    for i, scan in enumerate(scans):
        if not isinstance(scan, Scan):
            raise InputError(f"scans[{i}]: expected a gpom.Scan, got {type(scan).__name__}")
        chunk.append(i)
        beams += scan.n_beams
        if beams >= _BEAM_CHUNK:
            flush(chunk)
            chunk, beams = [], 0
    if chunk:
        flush(chunk)
    return [
        merge_hits(s, merge_resolution, anchor) if s else HitLabels.empty(dim, n_classes)
        for s in sets
    ]


def class_prior(hits: HitLabels) -> np.ndarray:
    """The class prior ``[K]``: the hits' label frequencies (weighted by the observations each
    stands for), :data:`PRIOR_COUNT` of each class added."""
    counts = (hits.weight[:, None] * hits.labels).sum(axis=0) + PRIOR_COUNT
    return counts / counts.sum()


# -- the class GP's hyperparameters ---------------------------------------------------------
def _class_kernel(kernel: Kernel, variance_bounds: tuple[float, float]) -> Kernel:
    """``kernel`` with every hyperparameter fixed but its variance, free within the bounds."""
    params = kernel.get_params()
    for name in kernel.hyperparameter_names:
        params[f"{name}_bounds"] = "fixed"
    params["variance_bounds"] = tuple(float(b) for b in variance_bounds)
    params["variance"] = float(np.clip(params["variance"], *variance_bounds))
    return type(kernel)(**params)


def _multi_output_lml(kernel: Kernel, noise: float, mu, S, Y, quadrature, gradient: bool):
    """The summed log marginal likelihood of the columns of ``Y [n, K]`` (one Gram matrix for
    all) and its gradient with respect to ``[kernel.theta, log noise]``."""
    out = kernel.expected(mu, S, eval_gradient=gradient, quadrature=quadrature)
    Kt, dK = out if gradient else (out, None)
    n, k = Y.shape
    A = Kt + noise**2 * np.eye(n)
    L = np.linalg.cholesky(A)
    alpha = cho_solve((L, True), Y, check_finite=False)
    lml = -0.5 * np.sum(Y * alpha) - k * np.log(np.diag(L)).sum() - 0.5 * n * k * np.log(2 * np.pi)
    if not gradient:
        return lml, None
    inner = alpha @ alpha.T - k * cho_solve((L, True), np.eye(n), check_finite=False)
    grad = 0.5 * np.einsum("ij,jip->p", inner, dK)
    return lml, np.append(grad, noise**2 * np.trace(inner))


def class_hyperparameters(
    kernel: Kernel,
    noise: float,
    noise_bounds: tuple[float, float] | str,
    regions: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    quadrature: Any = None,
) -> tuple[Kernel, float, float]:
    """The class GP's free hyperparameters (``kernel``'s free ones, and the noise unless
    ``noise_bounds`` is ``"fixed"``) maximising the summed log marginal likelihood of every
    output on ``regions`` (``(mean [n, d], cov [n, d, d], targets [n, K])``, each in its own
    frame). L-BFGS-B in log space from the given values. Returns ``(kernel, noise, lml)``."""
    from scipy.optimize import minimize  # here: tile workers never fit, nor import it

    fixed_noise = isinstance(noise_bounds, str)
    n_k = len(kernel.theta)
    theta0 = kernel.theta if fixed_noise else np.append(kernel.theta, np.log(noise))
    bounds = kernel.bounds
    if not fixed_noise:
        bounds = np.vstack([bounds, np.log(np.asarray(noise_bounds, dtype=float))])

    def split(theta):
        return kernel.with_theta(theta[:n_k]), noise if fixed_noise else float(np.exp(theta[n_k]))

    def objective(theta):
        k, s = split(theta)
        total, grad = 0.0, np.zeros(n_k + 1)
        for mu, S, Y in regions:
            try:
                part, g = _multi_output_lml(k, s, mu, S, Y, quadrature, True)
            except np.linalg.LinAlgError:
                return np.inf, np.zeros_like(theta)
            total, grad = total + part, grad + g
        grad = grad[:n_k] if fixed_noise else grad
        return -total, -grad

    if len(theta0) == 0:
        return kernel, noise, -float(objective(theta0)[0])
    start = np.clip(theta0, bounds[:, 0], bounds[:, 1])
    res = minimize(objective, start, jac=True, method="L-BFGS-B", bounds=bounds)
    k, s = split(res.x)
    return k, s, float(-res.fun)


# -- the occupancy's probability and its variance -------------------------------------------
def occupancy_variance(classifier: Any, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """The variance ``[M]`` of the probability of occupancy of a PLSC (its ``offset_``,
    ``scale_`` and prior-variance fade) over the latent Gaussian ``N(mean, var)``.

    The PLSC's probability is ``E[Phi((f - rho offset) / scale)]`` over the latent ``f``; its
    second moment is the bivariate normal ``Phi2(h, h; c)`` with
    ``h = (mean - rho offset) / sqrt(scale^2 + var)`` and ``c = var / (scale^2 + var)``, which is
    ``Phi(h) - 2 T(h, sqrt((1 - c) / (1 + c)))`` (Owen's T). A step (``scale = 0``) gives the
    Bernoulli's ``p (1 - p)``. The beta recalibration, if any, is left out (the probit's).
    """
    mean, var = np.asarray(mean, dtype=float), np.clip(np.asarray(var, dtype=float), 0.0, None)
    scale2 = float(classifier.scale_) ** 2
    prior = getattr(classifier, "prior_variance", None)
    rho = 1.0 if prior is None else np.clip(1.0 - var / prior, 0.0, 1.0)
    total = scale2 + var + 1e-12
    h = (mean - rho * float(classifier.offset_)) / np.sqrt(total)
    a = np.sqrt(np.clip(scale2 / (scale2 + 2.0 * var + 1e-300), 0.0, 1.0))
    p = ndtr(h)
    second = p - 2.0 * owens_t(h, a)
    return np.clip(second - p * p, 0.0, 0.25)


# -- the class field: tiles of multi-output GPs ---------------------------------------------
def _blend_multi(n: int, k: int, weights, results) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gpom.core.tiling.blend` for means ``[m, K]`` sharing one variance ``[m]``."""
    num, precision = np.zeros((n, k)), np.zeros(n)
    for (rows, w), (m, v) in zip(weights, results, strict=True):
        p = w / np.maximum(v, VARIANCE_FLOOR)
        num[rows] += p[:, None] * m
        precision[rows] += p
    return num / precision[:, None], 1.0 / precision


def _tree_predict(node: TileTree, X: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`~gpom.core.quadtree.TileTree.predict` of a tree of multi-output GPs: means
    ``[M, K]``, variance ``[M]`` at ``X [M, d]`` in the tile's frame."""
    if not node.children:
        if node.pruned:
            raise RuntimeError("TileTree: this part was left out of a tree built for others")
        local = X - node.offset
        if node.gp is None:
            return np.zeros((len(X), k)), node.kernel.diag(local)
        return node.gp.predict(local)
    w = child_weights(X - node.offset, node.size)
    weights, results = [], []
    for c, child in enumerate(node.children):
        rows = np.flatnonzero(w[:, c] > 0.0)
        if rows.size:
            weights.append((rows, w[rows, c]))
            results.append(_tree_predict(child, X[rows], k))
    return _blend_multi(len(X), k, weights, results)


def _nbytes(tree: TileTree | None) -> int:
    return 0 if tree is None else int(tree.nbytes)


class ClassField:
    """The class GP of a set of hits: tiles of multi-output GPs on the occupancy map's lattice,
    blended as its tiles are; the latent means (the prior ``pi`` added) and variance anywhere.

    Parameters
    ----------
    hits : the merged hits and their label vectors.
    prior : the class prior ``[K]``.
    tiling, margin : the occupancy map's tile lattice and margin.
    kernel, noise, quadrature : the class GP's covariance, noise and quadrature rule.
    max_points, split_points, min_tile_size : a tile's cap and its splits
        (:func:`gpom.core.quadtree.build_tile_tree`).
    seed : the seed of the hits' draw priorities.
    cache : tile GPs kept between queries (least recently used out first), at most
        :data:`~gpom.core.map_state.CACHE_BYTES` of them.
    """

    def __init__(
        self,
        hits: HitLabels,
        prior: np.ndarray,
        tiling: Tiling,
        margin: float,
        kernel: Kernel,
        noise: float,
        quadrature: Any,
        *,
        max_points: int,
        split_points: int | None,
        min_tile_size: float,
        seed: int,
        cache: int = 64,
    ) -> None:
        self.hits = hits
        self.prior = np.asarray(prior, dtype=float)
        self.tiling = tiling
        self.margin = float(margin)
        self.kernel = kernel
        self.noise = float(noise)
        self.quadrature = quadrature
        self.max_points = int(max_points)
        self.split_points = split_points
        self.min_tile_size = float(min_tile_size)
        self.cache = int(cache)
        self.priority = exponential_keys(hits.key, seed) / hits.weight
        self.tree = cKDTree(hits.mean) if len(hits) else None
        self.targets = hits.labels - self.prior  # centred: every row sums to 0
        self._trees: OrderedDict[tuple[int, ...], TileTree | None] = OrderedDict()
        self._bytes = 0

    @property
    def n_classes(self) -> int:
        return int(self.prior.size)

    def _fit_gp(self, mean: np.ndarray, cov: np.ndarray, y: np.ndarray) -> LocalGP:
        rows = np.rint(y).astype(np.int64) - 1  # the hits' rows (see tile_tree)
        return LocalGP(self.kernel, self.noise, self.quadrature).fit(mean, cov, self.targets[rows])

    def tile_tree(self, tile: np.ndarray, at: np.ndarray | None = None) -> TileTree | None:
        """The tree of multi-output GPs of ``tile`` (None: no hit in its window), fitted where
        the points ``at`` (the tile's frame) need it and kept for later queries."""
        key = tuple(int(t) for t in tile)
        base = None
        if key in self._trees:
            found = self._trees[key]
            self._trees.move_to_end(key)
            if found is None or found.complete or (at is not None and found.serves(at)):
                return found
            base = found
        idx = (
            np.zeros(0, dtype=np.int64)
            if self.tree is None
            else self.tiling.neighbours(self.tree, tile, self.margin)
        )
        if idx.size == 0:
            found = None
        else:
            found = build_tile_tree(
                self.hits.mean[idx],
                self.hits.cov[idx],
                (idx + 1).astype(float),  # every point a "hit"; its row, for _fit_gp
                self.priority[idx],
                centre=self.tiling.centre(tile),
                size=float(self.tiling.size),
                margin=self.margin,
                kernel=self.kernel,
                fit_gp=self._fit_gp,
                max_points=self.max_points,
                max_hit_fraction=1.0,
                split_points=self.split_points,
                min_size=self.min_tile_size,
                at=at,
                base=base,
            )
        if self.cache > 0:
            if key in self._trees:
                self._bytes -= _nbytes(self._trees.pop(key))
            self._trees[key] = found
            self._bytes += _nbytes(found)
            while len(self._trees) > self.cache or (
                self._bytes > CACHE_BYTES and len(self._trees) > 1
            ):
                self._bytes -= _nbytes(self._trees.popitem(last=False)[1])
        return found

    def latent(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent class means ``[M, K]`` (rows sum to 1; the prior where no hit is near) and
        variance ``[M]`` at points ``X [M, d]``."""
        k = self.n_classes
        groups = self.tiling.blend_groups(X)
        weights, results = [], []
        with single_blas_thread(), jitter_reported("SemanticGPMap.predict"):
            for tile, rows in groups:
                local = X[rows] - self.tiling.centre(tile)
                tree = self.tile_tree(tile, local)
                if tree is None:
                    results.append((np.zeros((rows.size, k)), self.kernel.diag(local)))
                else:
                    results.append(_tree_predict(tree, local, k))
                weights.append((rows, self.tiling.blend_weights(X[rows], tile)))
        if not groups:
            return np.broadcast_to(self.prior, (0, k)).copy(), np.zeros(0)
        mean, var = _blend_multi(len(X), k, weights, results)
        return mean + self.prior, var

    def nearest(self, X: np.ndarray, n: int = NEAREST_HITS) -> np.ndarray:
        """The mean label vector ``[M, K]`` of the ``n`` merged hits nearest each of ``X [M, d]``
        (by their inputs' means), :data:`PRIOR_COUNT` of the prior added (rows sum to 1; the
        prior with no hits)."""
        X = np.asarray(X, dtype=float)
        if self.tree is None or len(X) == 0:
            return np.broadcast_to(self.prior, (len(X), self.n_classes)).copy()
        n = min(int(n), len(self.hits))
        _, idx = self.tree.query(X, k=n)
        idx = np.asarray(idx).reshape(len(X), n)
        total = self.hits.labels[idx].sum(axis=1) + PRIOR_COUNT * self.prior
        return total / (n + PRIOR_COUNT)


# -- links ----------------------------------------------------------------------------------
def _softmax(m, prior, beta):
    return np.exp(log_softmax(beta * m, axis=1))


def _clip(m, prior, lam):
    q = np.clip(m, 0.0, None)
    s = q.sum(axis=1, keepdims=True)
    q = np.where(s > 0, q / np.where(s > 0, s, 1.0), prior)
    return (1.0 - lam) * q + lam * prior


def _softmax_link(m, share, prior, beta):
    soft = _softmax(m, prior, beta)
    return (1.0 - share)[:, None] * prior + share[:, None] * soft


def _clip_link(m, share, prior, lam):
    q = _clip(m, prior, lam)
    return (1.0 - share)[:, None] * prior + share[:, None] * q


def _fallback(prior, nearest, rho, sharpen, param):
    """The link's fallback ``[M, K]``: the class prior where the class GP explains
    :data:`NEAREST_RHO` of its prior variance or more, moving to the nearest hits' mean label
    vector ``nearest [M, K]`` through the link's ``sharpen(m, prior, param)`` as ``rho`` falls
    to 0."""
    u = np.clip(1.0 - np.asarray(rho) / NEAREST_RHO, 0.0, 1.0)[:, None]
    return (1.0 - u) * prior + u * sharpen(nearest, prior, param)


def _cross_entropy(q: np.ndarray, targets: np.ndarray) -> float:
    return float(-np.mean(np.sum(targets * np.log(np.clip(q, 1e-300, None)), axis=1)))


# -- the estimator --------------------------------------------------------------------------
class SemanticGPMap:
    """Semantic map from labelled scans with uncertain poses and ranges: ``P(free)`` and
    ``P(class k)`` anywhere, consistent with an occupancy map (module notes).

    Parameters
    ----------
    occupancy : the occupancy map. None: a :class:`~gpom.core.mapper.GPOccupancyMap` with its
        defaults, fitted by :meth:`fit`; an unfitted one: a copy of it fitted by :meth:`fit`; a
        fitted one: used as it is (it should be the map of the same scans).
    classes : the class ids, in category order (column ``k + 1`` of :meth:`predict_proba` is
        ``classes[k]``); None: the ids the scans' labels hold, sorted. Scans with
        ``label_probabilities`` need it unless their labels name every column's class.
    kernel : the class GP's covariance: None (the default) the occupancy map's fitted kernel,
        its signal variance learnt within ``variance_bounds``; a kernel: its free
        hyperparameters learnt from its values (e.g. a squared exponential's length scale).
    use_probabilities : a scan's ``label_probabilities``, where it has them, are its hits'
        label vectors (else its labels, one-hot).
    link : ``"softmax"`` or ``"clip"`` (module notes).
    calibrate : fit the link's parameters on held-out scans (the occupancy map's calibration
        folds, :func:`gpom.core.calibration.calibration_folds`; leave-one-out predictions on the
        fit windows with fewer than four scans); False: ``beta`` (softmax) or ``lam`` (clip)
        as given.
    beta, lam : the link's parameter when not calibrated (``gamma`` 1).
    label_noise : calibrate through the labels' confusion, estimated on the held-out hits
        (module notes): ``P(k | occupied)`` is then the true class's probability, not the next
        label's.
    noise, noise_bounds : the class GP's noise standard deviation (of a label vector's entry)
        and its bounds, or ``"fixed"``.
    variance_bounds : bounds of the class GP's signal variance; the kernel's other
        hyperparameters are the occupancy map's.
    optimize : learn the class GP's variance and noise (else the starting ones: the noise as
        given, the variance 0.25 clipped to its bounds).
    n_fit_regions, fit_points : the windows of hits (one tile plus its margins, those with the
        most hits of other classes than their window's most frequent one) the hyperparameters
        are learnt on, and the most hits of each (drawn by priority).
    max_points, split_points, min_tile_size : a class tile's cap and splits; None: the
        occupancy map's.
    random_state : seed of the hits' draw priorities; None: the occupancy map's.
    tile_cache : class tile GPs kept between queries.

    Attributes
    ----------
    occupancy_ : the fitted occupancy map.
    classes_ : the class ids ``[K]``, in category order.
    prior_ : the class prior ``[K]`` (the hits' label frequencies, :data:`PRIOR_COUNT` each
        added).
    hits_ : the merged hits (:class:`HitLabels`).
    kernel_, noise_ : the class GP's covariance and noise (``log_marginal_likelihood_`` their
        fit's).
    beta_, gamma_ : the link's parameters (``beta`` or ``lam``, and ``gamma``; module notes);
        ``calibration_`` what they were fitted on: ``"held-out"``, ``"leave-one-out"`` or
        ``"given"``; ``confusion_`` the labels' confusion ``[K, K]`` estimated there (the
        identity without ``label_noise`` or calibration).
    field_ : the class GP (:class:`ClassField`).
    n_scans_ : the labelled scans the map holds (fitted, updated and merged).
    """

    def __init__(
        self,
        occupancy: GPOccupancyMap | None = None,
        classes: Sequence[int] | None = None,
        *,
        kernel: Kernel | None = None,
        use_probabilities: bool = True,
        link: str = "softmax",
        calibrate: bool = True,
        beta: float = 5.0,
        lam: float = 0.01,
        label_noise: bool = True,
        noise: float = 0.3,
        noise_bounds: tuple[float, float] | str = (0.01, 2.0),
        variance_bounds: tuple[float, float] = (1e-3, 100.0),
        optimize: bool = True,
        n_fit_regions: int = 4,
        fit_points: int = 200,
        max_points: int | None = None,
        split_points: int | None = None,
        min_tile_size: float | None = None,
        random_state: int | None = None,
        tile_cache: int = 64,
    ) -> None:
        self.occupancy = occupancy
        self.classes = classes
        self.kernel = kernel
        self.use_probabilities = use_probabilities
        self.link = link
        self.calibrate = calibrate
        self.beta = beta
        self.lam = lam
        self.label_noise = label_noise
        self.noise = noise
        self.noise_bounds = noise_bounds
        self.variance_bounds = variance_bounds
        self.optimize = optimize
        self.n_fit_regions = n_fit_regions
        self.fit_points = fit_points
        self.max_points = max_points
        self.split_points = split_points
        self.min_tile_size = min_tile_size
        self.random_state = random_state
        self.tile_cache = tile_cache

    # -- fitting --------------------------------------------------------------------------
    def fit(self, scans: Sequence[Scan], progress: Progress | None = None) -> SemanticGPMap:
        """Fit the occupancy map (unless it came fitted), the class GP on the scans' labelled
        hits and the link on the hits of scans kept out of a second class GP.

        Parameters
        ----------
        scans : scans whose beams carry ``labels`` (class ids; negative: unlabelled) or
            ``label_probabilities`` (columns in ``classes`` order).
        progress : ``progress(done, total)`` of the occupancy map's training points.

        Returns
        -------
        self

        Raises
        ------
        InputError : a scan without labels, a label id not among ``classes``, probabilities
            of another width, no labelled hit.
        """
        self._check_params()
        scans = list(scans)
        if not scans:
            raise InputError("scans: no scans given")
        self.classes_ = self._classes_of(scans)
        occupancy = self.occupancy
        if occupancy is None:
            occupancy = GPOccupancyMap().fit(scans, progress)
        elif not hasattr(occupancy, "classifier_"):
            occupancy = copy.deepcopy(occupancy).fit(scans, progress)
        if occupancy.dim_ != scans[0].dim:
            raise InputError(f"occupancy: a {occupancy.dim_}-D map for {scans[0].dim}-D scans")
        self.occupancy_ = occupancy
        seed = self.seed_
        res = occupancy.merge_resolution
        folds = calibration_folds(len(scans)) if self.calibrate else None
        group = np.zeros(len(scans), dtype=np.int64) if folds is None else folds
        sets = hit_labels(
            scans,
            self.classes_,
            merge_resolution=res,
            anchor=occupancy.anchor_,
            group=group,
            probabilities=bool(self.use_probabilities),
        )
        hits = merge_hits(sets, res, occupancy.anchor_) if any(map(len, sets)) else None
        if hits is None:
            raise InputError("scans: no labelled hits")
        self.hits_ = hits
        self.prior_ = class_prior(hits)
        self._fit_hyperparameters(hits, seed)
        self.field_ = self._field(hits, seed)
        self._calibrate(sets, folds, seed)
        self.n_scans_ = len(scans)
        return self

    # -- growing a fitted map ---------------------------------------------------------------
    def update(
        self, scans: Sequence[Scan], progress: Progress | None = None, *, occupancy: bool = True
    ) -> SemanticGPMap:
        """Add labelled ``scans`` (taken after those already in the map, same frame): their
        hits merged into the class GP's as one fit on all the scans merges them, the class prior
        counted again over all the hits; the class GP's hyperparameters, the link and the
        labels' confusion stay as fitted (as :meth:`GPOccupancyMap.update
        <gpom.core.mapper.GPOccupancyMap.update>` keeps the occupancy map's). With
        ``occupancy`` the occupancy map is updated with the same scans first (False: it was
        updated already, e.g. with unlabelled scans as well). Raises
        :class:`~gpom.errors.InputError` for a scan without labels or with a label id not among
        :attr:`classes_` (nothing changed then)."""
        self._check_fitted()
        scans = list(scans)
        if not scans:
            return self
        occ = self.occupancy_
        (new,) = hit_labels(
            scans,
            self.classes_,
            merge_resolution=occ.merge_resolution,
            anchor=occ.anchor_,
            probabilities=bool(self.use_probabilities),
        )
        if occupancy:
            occ.update(scans, progress)
        self._grow(self._renumbered(new, self.n_scans_), len(scans))
        return self

    def merge(self, other: SemanticGPMap, *, occupancy: bool = True) -> SemanticGPMap:
        """Fuse another fitted semantic map of the same frame and classes into this one: its
        hits merged into this map's as if its scans had come after this map's, and (with
        ``occupancy``) its occupancy map into this one's
        (:meth:`~gpom.core.mapper.GPOccupancyMap.merge`); this map's hyperparameters, link and
        confusion are kept. Raises :class:`~gpom.errors.InputError` when the other is not a
        semantic map or its classes differ (nothing changed then)."""
        self._check_fitted()
        if not isinstance(other, SemanticGPMap):
            raise InputError(f"merge: a {type(other).__name__}, not a semantic map")
        other._check_fitted()
        if not np.array_equal(self.classes_, other.classes_):
            raise InputError(
                f"merge: the maps' classes differ ({self.classes_.tolist()} and "
                f"{other.classes_.tolist()})"
            )
        if other.dim_ != self.dim_:
            raise InputError(f"merge: a {other.dim_}-D map into a {self.dim_}-D one")
        if occupancy:
            self.occupancy_.merge(other.occupancy_)
        self._grow(self._renumbered(other.hits_, self.n_scans_), other.n_scans_)
        return self

    def _renumbered(self, hits: HitLabels, offset: int) -> HitLabels:
        """``hits`` of scans counted from ``offset``, their keys on this map's merge lattice."""
        occ = self.occupancy_
        scan = hits.scan + int(offset)
        points = TrainingSet(hits.mean, hits.cov, np.ones(len(hits)), scan)
        res = occ.merge_resolution
        if res is None:
            key = point_keys(points, None, occ.anchor_)
        else:
            key = merge_keys(points, res, occ.anchor_)
        return HitLabels(hits.mean, hits.cov, hits.labels, hits.weight, key, scan)

    def _grow(self, hits: HitLabels, n_scans: int) -> None:
        """Merge ``hits`` of ``n_scans`` new scans into the map's; the prior and the class GP
        made again from all of them."""
        occ = self.occupancy_
        if len(hits):
            self.hits_ = merge_hits([self.hits_, hits], occ.merge_resolution, occ.anchor_)
            self.prior_ = class_prior(self.hits_)
            self.field_ = self._field(self.hits_, self.seed_)
        self.n_scans_ += int(n_scans)

    @property
    def seed_(self) -> int:
        """The seed of the hits' draw priorities (``random_state``, or the occupancy map's)."""
        occ = self.occupancy_
        return int(occ.random_state if self.random_state is None else self.random_state)

    def prior_latent(self) -> tuple[np.ndarray, float]:
        """The class GP's latent means ``[K]`` and variance where no hit is near: the class
        prior and the kernel's variance (:meth:`class_proba_from_latent` gives the prior)."""
        self._check_fitted()
        v0 = float(self.kernel_.diag(np.zeros((1, self.occupancy_.dim_)))[0])
        return self.prior_.copy(), v0

    def _check_params(self) -> None:
        if self.link not in LINKS:
            raise InputError(f"link: expected one of {LINKS}, got {self.link!r}")
        if not (np.isfinite(self.beta) and self.beta > 0):
            raise InputError(f"beta: must be > 0, got {self.beta}")
        if not 0 <= self.lam <= 1:
            raise InputError(f"lam: must lie in [0, 1], got {self.lam}")
        if not self.noise > 0:
            raise InputError(f"noise: must be > 0, got {self.noise}")
        if int(self.fit_points) < 2 or int(self.n_fit_regions) < 1:
            raise InputError("fit_points: must be >= 2, n_fit_regions >= 1")
        if self.occupancy is not None and not isinstance(self.occupancy, GPOccupancyMap):
            raise InputError(
                f"occupancy: expected a GPOccupancyMap, got {type(self.occupancy).__name__}"
            )

    def _classes_of(self, scans: list[Scan]) -> np.ndarray:
        if self.classes is not None:
            classes = np.asarray(self.classes).ravel()
            if classes.size == 0 or classes.dtype.kind not in "iu":
                raise InputError(f"classes: expected integer class ids, got {self.classes!r}")
            if len(np.unique(classes)) != len(classes):
                raise InputError(f"classes: has repeated ids: {classes.tolist()}")
            return classes.astype(np.int64)
        found = []
        for i, scan in enumerate(scans):
            if not isinstance(scan, Scan):
                raise InputError(f"scans[{i}]: expected a gpom.Scan, got {type(scan).__name__}")
            if scan.labels is None:
                raise InputError(
                    f"scans[{i}]: no labels; with label_probabilities alone give classes="
                )
            lab = scan.labels[scan.hit_mask()]
            found.append(np.unique(lab[lab >= 0]))
        classes = np.unique(np.concatenate(found))
        if classes.size == 0:
            raise InputError("scans: no labelled hits")
        widths = {
            s.label_probabilities.shape[1] for s in scans if s.label_probabilities is not None
        }
        if self.use_probabilities and widths and widths != {classes.size}:
            raise InputError(
                f"scans: label_probabilities have {sorted(widths)} columns and the labels name "
                f"{classes.size} classes ({classes.tolist()}): give classes="
            )
        return classes

    def _tile_settings(self) -> dict:
        occ = self.occupancy_
        return dict(
            max_points=int(self.max_points if self.max_points is not None else occ.max_points),
            split_points=self.split_points if self.split_points is not None else occ.split_points,
            min_tile_size=float(
                self.min_tile_size if self.min_tile_size is not None else occ.min_tile_size
            ),
        )

    def _field(self, hits: HitLabels, seed: int) -> ClassField:
        occ = self.occupancy_
        return ClassField(
            hits,
            self.prior_,
            occ.tiling_,
            float(occ.margin),
            self.kernel_,
            self.noise_,
            occ.quadrature_,
            seed=seed,
            cache=int(self.tile_cache),
            **self._tile_settings(),
        )

    def _regions(self, hits: HitLabels, seed: int) -> list[tuple[np.ndarray, ...]]:
        """The fit windows' hits (in each window's frame): the ``n_fit_regions`` windows of a
        tile and its margins, on the tile lattice, with the most hits of other classes than
        their most frequent one (the most hits where no window has two classes)."""
        occ = self.occupancy_
        side = float(occ.tile_size) + 2.0 * float(occ.margin)
        cell = np.floor((hits.mean - occ.tiling_.origin) / side).astype(np.int64)
        keys, inverse = unique_indices(cell)
        top = np.argmax(hits.labels, axis=1)
        k = hits.labels.shape[1]
        per = np.bincount(inverse * k + top, minlength=len(keys) * k).reshape(-1, k)
        minority = per.sum(axis=1) - per.max(axis=1)
        score = minority * (len(hits) + 1) + per.sum(axis=1)  # minority first, then size
        best = np.argsort(-score, kind="stable")[: int(self.n_fit_regions)]
        priority = exponential_keys(hits.key, seed) / hits.weight
        regions = []
        for b in best:
            rows = np.flatnonzero(inverse == b)
            rows = rows[np.argsort(priority[rows], kind="stable")[: int(self.fit_points)]]
            centre = occ.tiling_.origin + (keys[b] + 0.5) * side
            regions.append(
                (hits.mean[rows] - centre, hits.cov[rows], hits.labels[rows] - self.prior_)
            )
        return regions

    def _fit_hyperparameters(self, hits: HitLabels, seed: int) -> None:
        if self.kernel is None:  # the occupancy map's shape, its own variance
            start = _class_kernel(self.occupancy_.kernel_, self.variance_bounds)
            start = start.with_theta(np.log([np.clip(0.25, *self.variance_bounds)]))
        else:
            start = copy.deepcopy(self.kernel)
        noise = float(self.noise)
        lml = None
        if self.optimize and len(hits) >= 2:
            regions = self._regions(hits, seed)
            quadrature = self.occupancy_.quadrature_.for_kernel(start)
            with single_blas_thread(), jitter_reported("SemanticGPMap.fit"):
                start, noise, lml = class_hyperparameters(
                    start, noise, self.noise_bounds, regions, quadrature
                )
        self.kernel_, self.noise_, self.log_marginal_likelihood_ = start, noise, lml
        log.info("class GP: %r, noise %.4g (lml %s)", start, noise, lml)

    # -- calibration ------------------------------------------------------------------------
    def _calibrate(self, sets: list[HitLabels], folds: np.ndarray | None, seed: int) -> None:
        self.beta_ = float(self.beta if self.link == "softmax" else self.lam)
        self.gamma_ = 1.0
        self.confusion_ = np.eye(self.n_classes_)
        self.calibration_ = "given"
        if not self.calibrate:
            return
        labelled = None
        if folds is not None:
            labelled = self._held_out(sets, int(folds.max()), seed)
            source = "held-out"
        if labelled is None or len(labelled[2]) < 2:
            labelled = self._leave_one_out(seed)
            source = "leave-one-out"
        if labelled is None:
            return
        self.beta_, self.gamma_ = self._fit_link(*labelled)
        self.calibration_ = source
        n = len(labelled[2])
        log.info(
            "class link %s: %.4g, gamma %.4g (on %d %s hits)",
            self.link,
            self.beta_,
            self.gamma_,
            n,
            source,
        )

    def _held_out(self, sets: list[HitLabels], n_folds: int, seed: int):
        res, anchor = self.occupancy_.merge_resolution, self.occupancy_.anchor_
        parts = []
        for k in range(1, n_folds + 1):
            held = sets[k]
            rest = [s for j, s in enumerate(sets) if j != k and len(s)]
            if not len(held) or not rest:
                continue
            priority = exponential_keys(held.key, seed) / held.weight
            pick = np.sort(np.argsort(priority, kind="stable")[: CALIBRATION_HITS // n_folds])
            targets = held.subset(pick)
            field = self._field(merge_hits(rest, res, anchor), seed)
            m, v = field.latent(targets.mean)
            parts.append((m, v, targets.labels))
        if not parts:
            return None
        return tuple(np.concatenate(p) for p in zip(*parts, strict=True))

    def _leave_one_out(self, seed: int):
        regions = self._regions(self.hits_, seed)
        parts = []
        for mu, S, Y in regions:
            if len(Y) < 2:
                continue
            gp = LocalGP(self.kernel_, self.noise_, self.occupancy_.quadrature_).fit(mu, S, Y)
            inv = cho_solve((gp.L_, True), np.eye(len(Y)), check_finite=False)
            d = np.diag(inv)
            m = Y - gp.alpha_ / d[:, None] + self.prior_
            v = np.clip(1.0 / d - self.noise_**2, 0.0, None)
            parts.append((m, v, Y + self.prior_))
        if not parts:
            return None
        return tuple(np.concatenate(p) for p in zip(*parts, strict=True))

    def _rho(self, v: np.ndarray) -> np.ndarray:
        v0 = float(self.kernel_.diag(np.zeros((1, self.occupancy_.dim_)))[0])
        return np.clip(1.0 - np.asarray(v) / v0, 0.0, 1.0)

    def _fit_link(self, m: np.ndarray, v: np.ndarray, targets: np.ndarray) -> tuple[float, float]:
        """The link's ``(beta or lam, gamma)`` minimising the cross-entropy of ``targets``
        (through the labels' confusion, with ``label_noise``) at latent means ``m`` and
        variances ``v``."""
        from scipy.optimize import minimize

        rho, prior = self._rho(v), self.prior_
        k = prior.size
        confusion = np.eye(k)
        if self.label_noise:  # held-out labels: the true class through the labels' confusion
            decided = np.argmax(m, axis=1)
            for c in range(k):
                rows = decided == c
                confusion[c] = (targets[rows].sum(axis=0) + CONFUSION_COUNT * confusion[c]) / (
                    rows.sum() + CONFUSION_COUNT
                )
        self.confusion_ = confusion
        if self.link == "softmax":
            first, link, starts = _BETA_BOUNDS, _softmax_link, (5.0, 20.0, 2.0)
        else:
            first, link, starts = _LAMBDA_BOUNDS, _clip_link, (0.01, 0.1, 1e-4)
        bounds = np.log([first, GAMMA_BOUNDS])

        n = len(targets)

        def objective(t):
            share = rho ** np.exp(t[1])
            ce = _cross_entropy(link(m, share, prior, np.exp(t[0])) @ confusion, targets)
            return ce + 0.5 * t[1] ** 2 / n  # gamma's log-normal prior: 1 unless data say

        found = [
            minimize(
                objective,
                np.clip(np.log([a, g]), bounds[:, 0], bounds[:, 1]),
                method="Nelder-Mead",
                bounds=bounds,
            )
            for a, g in zip(starts, (1.0, 0.3, 0.05), strict=True)
        ]
        best = min(found, key=lambda r: r.fun)
        return float(np.exp(best.x[0])), float(np.exp(best.x[1]))

    # -- prediction -------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "field_"):
            raise NotFittedError("SemanticGPMap is not fitted yet: call fit(scans) first")

    def _check_points(self, X: np.ndarray) -> np.ndarray:
        self._check_fitted()
        return self.occupancy_._check_points(X)  # the same space as its occupancy map

    @property
    def dim_(self) -> int:
        """The dimension of the map's space: 2 or 3."""
        return self.hits_.dim

    @property
    def n_classes_(self) -> int:
        """``K``, the classes (the categories are ``K + 1``: free and the classes)."""
        return len(self.classes_)

    def class_proba_from_latent(
        self, mean: np.ndarray, var: np.ndarray, nearest: np.ndarray | None = None
    ) -> np.ndarray:
        """``P(k | occupied)`` ``[M, K]`` (rows sum to 1) from the class GP's latent means
        ``[M, K]`` and variance ``[M]`` (:meth:`predict_class_latent`), through the link.
        ``nearest [M, K]``: the nearest hits' mean label vectors at the points
        (:meth:`predict_nearest_labels`), the link's fallback where the class GP explains
        little (module notes); None: the class prior there."""
        self._check_fitted()
        mean = np.asarray(mean)
        rho = self._rho(var)
        share = rho**self.gamma_
        sharpen = _softmax if self.link == "softmax" else _clip
        if nearest is None:
            base = np.broadcast_to(self.prior_, mean.shape)
        else:
            base = _fallback(self.prior_, np.asarray(nearest), rho, sharpen, self.beta_)
        q = (1.0 - share)[:, None] * base + share[:, None] * sharpen(mean, self.prior_, self.beta_)
        return q / q.sum(axis=1, keepdims=True)

    def predict_nearest_labels(self, X: np.ndarray) -> np.ndarray:
        """The mean label vector ``[M, K]`` of the :data:`NEAREST_HITS` merged hits nearest each
        of ``X [M, d]`` (:data:`PRIOR_COUNT` of the prior added): the link's fallback where the
        class GP explains little."""
        return self.field_.nearest(self._check_points(X))

    def class_variance(self, q: np.ndarray, var: np.ndarray) -> np.ndarray:
        """``Var[P(k | occupied)]`` ``[M, K]`` of class probabilities ``q [M, K]`` whose latent
        variance is ``var [M]``: the moment-matched Dirichlet's (module notes)."""
        k = q.shape[1]
        spread = np.clip(1.0 - np.sum(q * q, axis=1), 1e-12, None)
        share = np.clip(k * np.asarray(var) / spread, 0.0, 1.0)  # 1 / (a0 + 1)
        return q * (1.0 - q) * share[:, None]

    def predict_class_latent(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The class GP's latent means ``[M, K]`` (rows sum to 1; the prior where no hit is
        near) and its latent variance ``[M]`` at points ``X [M, d]``."""
        return self.field_.latent(self._check_points(X))

    def predict_class_proba(self, X: np.ndarray) -> np.ndarray:
        """``P(k | occupied, x)`` ``[M, K]`` at points ``X [M, d]`` (rows sum to 1)."""
        X = self._check_points(X)
        m, v = self.field_.latent(X)
        return self.class_proba_from_latent(m, v, self.field_.nearest(X))

    def predict_distribution(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict_proba` and :meth:`predict_variance` at once (one pass over the
        tiles): two ``[M, K + 1]`` arrays."""
        X = self._check_points(X)
        mean, var = self.occupancy_.predict(X)
        p = self.occupancy_.proba_from_latent(mean, var)
        vp = occupancy_variance(self.occupancy_.classifier_, mean, var)
        m, v = self.field_.latent(X)
        q = self.class_proba_from_latent(m, v, self.field_.nearest(X))
        vq = self.class_variance(q, v)
        proba = np.empty((len(X), self.n_classes_ + 1))
        proba[:, 0] = 1.0 - p
        proba[:, 1:] = p[:, None] * q
        variance = np.empty_like(proba)
        variance[:, 0] = vp
        variance[:, 1:] = (p * p)[:, None] * vq + vp[:, None] * (q * q) + vp[:, None] * vq
        return proba, variance

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Category probabilities ``[M, K + 1]`` at points ``X [M, d]``: column 0 free
        (``1 - P(occupied)``), column ``k`` the class ``classes_[k - 1]``
        (``P(occupied) P(k | occupied)``); rows sum to 1 and columns ``1 .. K`` to the
        occupancy map's probability."""
        return self.predict_distribution(X)[0]

    def predict_variance(self, X: np.ndarray) -> np.ndarray:
        """The variance of each category's probability ``[M, K + 1]`` at points ``X [M, d]``
        (module notes)."""
        return self.predict_distribution(X)[1]

    def predict(self, X: np.ndarray) -> np.ndarray:
        """The most probable category ``[M]`` at points ``X [M, d]``: 0 free, ``k`` the class
        ``classes_[k - 1]`` (ties to the lower index)."""
        return np.argmax(self.predict_proba(X), axis=1)

    def encode_labels(self, labels: np.ndarray, free_label: Any = 0) -> np.ndarray:
        """Category indices ``[M]`` of class ids ``labels`` (``k`` for ``classes_[k - 1]``;
        ``free_label`` is 0): ground truth in the terms of :meth:`predict`."""
        self._check_fitted()
        lab = np.asarray(labels).ravel()
        out = np.zeros(len(lab), dtype=np.int64)
        cls = lab != free_label
        out[cls] = _encode(self.classes_, lab[cls], "labels") + 1
        return out
