"""The Bayesian occupancy map estimator: ``GPOccupancyMap().fit(scans)``, then predict anywhere.

The method of ``docs/architecture.md``, from :mod:`gpom.core.training` (labelled Gaussian inputs)
through hyperparameter learning on a dense sub-region
(:func:`gpom.core.gp.optimize_hyperparameters`), the PLSC fitted on that region's leave-one-out
predictions (:mod:`gpom.core.classifier`), to tiled local inference (:mod:`gpom.core.tiling`,
:class:`gpom.core.gp.LocalGP`) at any set of query points.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np

from gpom.core.calibration import (
    Calibration,
    calibrate,
    calibration_folds,
    fold_calibration,
    prior_variance,
    refresh_calibration,
)
from gpom.core.classifier import Occupancy, classify
from gpom.core.geometry import MAX_COORDINATE
from gpom.core.gp import LocalGP, jitter_collected, jitter_reported, optimize_hyperparameters
from gpom.core.grid import OccupancyGrid, grid_points
from gpom.core.map_state import TILE_CACHE, MapState
from gpom.core.quadtree import TileTree, build_tile_tree
from gpom.core.scan import Scan
from gpom.core.tiling import Tiling, blend, stratified_subsample, unique_indices
from gpom.core.training import (
    Lattice,
    TrainingSet,
    cell_sizes,
    check_heading_spread,
    combine,
    lattice_corner,
    merge_anchor,
    require_points,
    training_point_sets,
)
from gpom.errors import InputError, NotFittedError
from gpom.kernels import GaussHermite, Kernel, NeuralNetworkKernel
from gpom.utils.processes import single_blas_thread

__all__ = [
    "UNSEEN_FLOOR",
    "UNSEEN_PRIOR",
    "GPOccupancyMap",
    "default_kernel",
]

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


class TileFit(NamedTuple):
    """A tile's fitted GP as the map state keeps it: the tree of its GPs (None: no data, the
    prior) and what kind of tile it is (``"empty_tiles"``, ``"single_class_tiles"`` or None),
    as the query's counts name it."""

    tree: TileTree | None
    kind: str | None


#: In a 3-D map, space whose latent variance is this many times what seen free space keeps (the
#: median at the calibration's free points, ``variance_floor_``) or more is unsure, whatever its
#: probability: no ray reached it (behind walls, out of every field of view), and the GP's mean
#: only carries the walls on into it. Measured against what the sensors could see
#: (``python benchmarks/experiments/unseen_space.py``, ``docs/3d.md``): of the simulated rooms'
#: voxels no sensor saw, 16 % (LiDAR) and 14 % (depth camera) stay classified, against 92 % and
#: 67 % by the thresholds alone; 1.3 % and 0.3 % of the seen ones turn unsure. Planar maps keep
#: the thresholds alone: there the GP's guesses between and beyond the beams are what a planner
#: and the exploration scores use (``docs/3d.md``, "Space no ray reached").
UNSEEN_FLOOR = 5.0

#: ... or at least this share of the prior variance, where that is less: a map whose seen free
#: space keeps much of the prior's variance (a short learnt length scale on sparse outdoor
#: keyframes: a fifth to a third of it) would otherwise classify space no ray reached by the
#: prior's probability alone.
UNSEEN_PRIOR = 0.5

#: A 3-D raster computes the voxels within about this many of the kernel's length scales of a
#: training point (its smallest ``lengthscale``; None: every voxel of a tile with data). Beyond
#: it the map is its prior, unsure, as the GP's own variance says there: on the simulated rooms
#: and on real LiDAR keyframes every voxel farther than four length scales from the training
#: points is unsure when computed (``docs/3d.md``, "Large maps").
REACH_LENGTHS: float | None = 4.0
#: ... measured on a lattice of cells of ``REACH_LENGTHS / REACH_STEPS`` length scales: a voxel
#: is computed when a cell holding a training point is within ``REACH_STEPS`` cells of its own
#: along every axis: every voxel within the reach of a training point along every axis is,
#: none beyond ``(REACH_STEPS + 1) / REACH_STEPS`` of it.
REACH_STEPS = 4


def default_kernel() -> NeuralNetworkKernel:
    """The map's default covariance: the neural-network kernel with its bias fixed at 10 and
    its variance learnt up to 100.

    Across a tile (a few metres, in the tile's own frame) a large bias makes the kernel nearly
    stationary, and its local shape depends on the bias and the length scale through their
    product: learnt together they slide along that ridge (bias 35-147 with the length scale at
    its 0.05 m bound on two development logs, at the same scores), so the bias is fixed where
    every fit ended when it was learnt up to 10. The variance's bound of 10 held the simulated
    street's dense fit, whose optimum lies at 30 (``docs/calibration.md``).
    """
    return NeuralNetworkKernel(bias=10.0, bias_bounds="fixed", variance_bounds=(0.1, 100.0))


class GPOccupancyMap:
    """Gaussian-process occupancy map from scans with uncertain poses and ranges.

    Parameters
    ----------
    kernel : covariance function; default :func:`default_kernel`. Its values are the
        starting point of the hyperparameter search (or are used as they are if ``optimize`` is
        False); its bounds say what may change.
    noise, noise_bounds : observation noise std of the targets ``y = +-1``; bounds or "fixed".
    quadrature_points : the fewest Gauss-Hermite nodes per axis of an input that is not a point,
        for expected kernels without a closed form; inputs spread widely against the kernel's
        length scale get more (:class:`~gpom.kernels.quadrature.GaussHermite`).
    free_spacing, free_offset, near_hit_offsets, free_noise_margin : how free samples are laid
        along each beam; none closer to a hit than ``free_noise_margin`` range standard
        deviations (see :func:`gpom.core.training.training_points`).
    free_far : past this distance from a 3-D beam's end [m] its free samples thin out, their
        spacing growing in proportion to the distance (None: ``free_spacing`` all along; a
        LiDAR's 30 m ray 17 samples, not 60); planar beams keep ``free_spacing`` all along
        (``docs/3d.md``: measured on held-out scans and against the simulated rooms' truth, it
        helps 3-D maps and not planar ones).
    merge_resolution : merge the points of each class in each cell of this size [m] into one
        that carries them all (:func:`gpom.core.training.merge`): hundreds of scans of the same wall
        become one point whose weight counts them; a tile's capped draw picks points in
        proportion to their weights, as it would pick from the unmerged points. None keeps
        every point.
    free_merge_resolution : the cell size [m] free points merge on, a whole multiple of
        ``merge_resolution`` (None: the same). Coarser cells bound a long log's points by the
        area it saw with fewer points a square metre (``docs/growth.md``: 0.2 m keeps a fifth
        of the development logs' points at similar scores, and loses where scans are sparse).
    tile_size, margin : side of a square inference tile and the margin of training data around
        it [m].
    max_points, max_hit_fraction : cap on the training points of one tile, drawn stratified by
        class with at most this share of hits.
    split_points, min_tile_size : a tile whose window holds more than ``split_points`` training
        points is served by four GPs of half its side and margin, recursively down to
        ``min_tile_size`` [m] (:mod:`gpom.core.quadtree`, ``docs/dense.md``); None: one GP a tile.
    fit_points : cap on the points of each fit region for the hyperparameters (the same
        stratified draw, a subset of the tile's): the marginal likelihood's cost grows with its
        cube, so the hyperparameters are learnt on a subsample and inference uses
        ``max_points``; the PLSC is fitted on the leave-one-out predictions of the regions with
        ``max_points``, as tiles predict.
    optimize : learn the hyperparameters by maximising the marginal likelihood.
    fit_region : ``(x0, y0, x1, y1)`` of the sub-region for hyperparameters and the PLSC;
        default: the tile-sized window (tile plus margins) with the most points of its rarer class.
    n_restarts : extra random starts of the hyperparameter optimiser.
    recalibrate : map the PLSC's probability by a beta calibration fitted on the same
        predictions, faded where no data inform (:class:`~gpom.core.classifier.PLSC`,
        ``docs/dense.md``): lower calibration error at held-out points of real logs, but places
        the data explain in part rank differently against unseen ones (the simulated street's
        dense AUC 0.968 against 0.994), so off by default.
    free_threshold, occupied_threshold : probabilities at or below / at or above which
        :meth:`classify` says free / occupied.
    random_state : seed of every random choice (subsamples, restarts).
    n_jobs : processes building the training points in :meth:`fit`, and threads computing the
        tiles of a query (:meth:`predict` and the rest, the PLSC's calibration in :meth:`fit`);
        the same points and the same bits either way. A whole raster's tiles are spread over
        processes by :mod:`gpom.parallel.backends`.
    refresh_every : in :meth:`update`, relearn the hyperparameters (warm-started from the
        current ones) and the PLSC once this many new scans have come, in the update that
        brings them, before its scans go in: the PLSC is calibrated on the map's predictions
        at those scans' test points, scans the map has not seen (leave-one-out for updates of
        fewer than 20 scans, as :meth:`fit` decides, or when too few of their points lie near
        its data). None (the default) keeps those of :meth:`fit`.
        ``updates_`` records which.
    tile_cache : fitted tile GPs kept between queries (0: none); :meth:`update` drops those
        whose data changed, so a query after an update refits only those tiles.

    Attributes
    ----------
    training_ : the :class:`~gpom.core.training.TrainingSet` of every scan.
    kernel_, noise_ : the learnt hyperparameters (``log_marginal_likelihood_`` their fit's).
    variance_floor_ : the latent variance seen free space keeps (the median at the
        calibration's free points); in 3-D, :meth:`classes_from_latent` calls space of
        :data:`UNSEEN_FLOOR` times it (or :data:`UNSEEN_PRIOR` of the prior variance, where
        less) or more unsure.
    classifier_ : the fitted :class:`~gpom.core.classifier.PLSC`; ``calibration_`` says what it was
        fitted on: ``"held-out"`` (scans kept out of a second map,
        :data:`~gpom.core.calibration.CALIBRATION_EVERY`) or ``"leave-one-out"`` (too few scans, or
        too few held-out points near the data).
    state_ : the :class:`~gpom.core.map_state.MapState` (points, tiles, priorities, cached tile
        GPs).
    n_scans_ : scans in the map (fitted, updated and merged).
    updates_ : how the map grew after :meth:`fit`: ``fitted_scans``, ``updated_scans``,
        ``merged_scans``, ``hyperparameters`` (``"as fitted"`` or ``"refreshed"``),
        ``refreshed_at`` (``n_scans_`` at each refresh).
    """

    def __init__(
        self,
        kernel: Kernel | None = None,
        noise: float = 0.3,
        noise_bounds: tuple[float, float] | str = (0.05, 1.0),
        *,
        quadrature_points: int = 2,
        free_spacing: float = 0.5,
        free_offset: float = 0.05,
        near_hit_offsets: Sequence[float] = (0.15, 0.3),
        free_noise_margin: float = 2.0,
        free_far: float | None = 2.0,
        merge_resolution: float | None = 0.05,
        free_merge_resolution: float | None = None,
        tile_size: float = 2.0,
        margin: float = 1.0,
        max_points: int = 300,
        split_points: int | None = 300,
        min_tile_size: float = 0.25,
        max_hit_fraction: float = 0.5,
        fit_points: int = 150,
        optimize: bool = True,
        fit_region: tuple[float, float, float, float] | None = None,
        n_fit_regions: int = 4,
        n_restarts: int = 1,
        recalibrate: bool = False,
        free_threshold: float = 0.3,
        occupied_threshold: float = 0.7,
        random_state: int = 0,
        n_jobs: int = 1,
        refresh_every: int | None = None,
        tile_cache: int = TILE_CACHE,
    ) -> None:
        self.kernel = kernel
        self.noise = noise
        self.noise_bounds = noise_bounds
        self.quadrature_points = quadrature_points
        self.free_spacing = free_spacing
        self.free_offset = free_offset
        self.near_hit_offsets = near_hit_offsets
        self.free_noise_margin = free_noise_margin
        self.free_far = free_far
        self.merge_resolution = merge_resolution
        self.free_merge_resolution = free_merge_resolution
        self.tile_size = tile_size
        self.margin = margin
        self.max_points = max_points
        self.split_points = split_points
        self.min_tile_size = min_tile_size
        self.max_hit_fraction = max_hit_fraction
        self.fit_points = fit_points
        self.optimize = optimize
        self.fit_region = fit_region
        self.n_fit_regions = n_fit_regions
        self.n_restarts = n_restarts
        self.recalibrate = recalibrate
        self.free_threshold = free_threshold
        self.occupied_threshold = occupied_threshold
        self.random_state = random_state
        self.n_jobs = n_jobs
        self.refresh_every = refresh_every
        self.tile_cache = tile_cache

    # -- fitting --------------------------------------------------------------------------
    def fit(self, scans: Sequence[Scan], progress: Progress | None = None) -> GPOccupancyMap:
        """Build training points from ``scans`` (any mix of platforms, in the order they were
        taken), learn hyperparameters on a few dense sub-regions and calibrate the PLSC on scans
        kept out of a second map (:data:`~gpom.core.calibration.CALIBRATION_EVERY`; leave-one-out
        predictions when there are too few scans). The map itself is made of all the scans.
        ``progress(scans done, scans)`` follows the training points (most of a long log's fit)."""
        self._check_params()
        scans = list(scans)
        settings = self._point_settings()
        folds = calibration_folds(len(scans))
        if len(scans) == 0:
            raise InputError("scans: no scans given")
        res = self._lattice()
        first = np.asarray(scans[0].pose[: scans[0].dim], dtype=float)
        anchor = first if res is None else merge_anchor(scans, res)  # the sets' lattice
        if folds is None:  # too few scans to keep any out: leave-one-out
            (training,) = training_point_sets(
                scans, np.zeros(len(scans), dtype=np.int64), progress=progress, **settings
            )
            calibration = None
        else:
            sets = training_point_sets(scans, folds, progress=progress, **settings)
            training = combine(sets, res, anchor)
            calibration = fold_calibration(scans, folds, sets, res, anchor, self.random_state)
        self.fit_training(require_points(training), calibration=calibration, anchor=anchor)
        self.n_scans_ = len(scans)
        self.updates_["fitted_scans"] = len(scans)
        return self

    def fit_training(
        self,
        training: TrainingSet,
        calibration: Calibration | None = None,
        anchor: np.ndarray | None = None,
    ) -> GPOccupancyMap:
        """Fit on an already built :class:`~gpom.core.training.TrainingSet`.

        ``calibration`` is ``(the training set less some scans, the test points of those scans)``
        (:meth:`fit` makes it; :func:`gpom.core.held_out.uniform_held_out_points`), or a list of
        such pairs (cross-fitted folds): the PLSC is fitted on the predictions at the points of
        a map of the first, with this map's hyperparameters. Without it, on the leave-one-out
        predictions of the fit regions.
        ``anchor [d]`` is a corner of the merge and tile lattices (:func:`fit` passes the
        :func:`~gpom.core.training.merge_anchor` of its scans; default: the lattice corner nearest
        the data's lower-left corner).
        """
        self._check_params()
        if len(training) == 0:
            raise InputError("training set is empty")
        if np.unique(training.y).size < 2:
            raise InputError("training set has one class only: need hits and free space")
        # every tile caps its points by a priority per point (see stratified_subsample), so
        # overlapping tiles share the points they overlap on, drawn in proportion to the
        # observations a (merged) point carries; the priorities are functions of the points'
        # identities, so a map updated scan by scan draws as the batch map (gpom.core.map_state)
        if anchor is None:
            low, lattice = training.mean.min(axis=0), self._lattice()
            anchor = low if lattice is None else lattice_corner(low, lattice)
        self.anchor_ = np.asarray(anchor, dtype=float)
        self.state_ = self._new_state(training)
        # the nodes of each input from its spread against the fitted kernel's length scale
        # (fixed at the starting kernel's while the hyperparameters are fitted)
        self.quadrature_ = GaussHermite(self.quadrature_points)
        self.n_scans_ = int(training.scan.max()) + 1
        self.updates_ = dict(
            fitted_scans=self.n_scans_,
            updated_scans=0,
            merged_scans=0,
            hyperparameters="as fitted",
            refreshed_at=[],
        )
        rng = np.random.default_rng(self.random_state)
        regions = self._regions()
        kernel = copy.deepcopy(self.kernel) if self.kernel is not None else default_kernel()
        with single_blas_thread(), jitter_reported("GPOccupancyMap.fit"):  # jitter logged once
            self._fit_hyperparameters(kernel, regions, rng)
            self.classifier_, self.calibration_, self.variance_floor_ = calibrate(
                self, regions, calibration, rng
            )
        return self

    # -- growing a fitted map ---------------------------------------------------------------
    def update(self, scans: Sequence[Scan], progress: Progress | None = None) -> GPOccupancyMap:
        """Add ``scans`` (taken after those already in the map, same frame) to the fitted map,
        as scikit-learn's ``partial_fit``: their training points are merged into the map's, and
        the tiles whose data changed are refitted when next queried (the others' GPs are kept,
        :attr:`tile_cache`). The hyperparameters and the PLSC stay as fitted unless
        ``refresh_every`` says otherwise (:meth:`refresh`). With them unchanged, fitting on the
        first scans and updating with the rest gives the map of one fit on all the scans (up to
        float reassociation in the merged points' means)."""
        self._check_fitted()
        scans = list(scans)
        if not scans:
            return self
        if not getattr(self, "heading_warned_", False):  # once a model, not once a scan
            self.heading_warned_ = check_heading_spread(scans)
        (training,) = training_point_sets(
            scans,
            np.zeros(len(scans), dtype=np.int64),
            progress=progress,
            check_spread=False,
            **self._point_settings(),
        )
        every, refreshed = self.refresh_every, self.updates_["refreshed_at"]
        since = self.n_scans_ - (refreshed[-1] if refreshed else self.updates_["fitted_scans"])
        due = every is not None and since + len(scans) >= int(every)
        if due:  # before the scans go in: they are the calibration's held-out scans
            self._refresh(scans)
        self._add(training, len(scans))
        self.updates_["updated_scans"] += len(scans)
        if due:
            refreshed.append(self.n_scans_)
        return self

    def merge(self, other: GPOccupancyMap) -> GPOccupancyMap:
        """Fuse another fitted map of the same frame (another robot's, or another log's) into
        this one: its training points are merged into this map's as if its scans had come after
        this map's; this map's hyperparameters and PLSC are kept. Both maps need the same
        settings of their points and tiles."""
        self._check_fitted()
        other._check_fitted()
        shaping = (
            "merge_resolution",
            "free_merge_resolution",
            "tile_size",
            "margin",
            "max_points",
            "split_points",
            "min_tile_size",
            "max_hit_fraction",
            "random_state",
        )
        differ = [k for k in shaping if getattr(self, k, None) != getattr(other, k, None)]
        lattice = self._lattice()
        if lattice is not None and not differ:
            step = (other.anchor_ - self.anchor_) / max(cell_sizes(lattice))  # both lattices
            if not np.allclose(step, np.round(step), atol=1e-6):
                differ.append("merge lattice")
        if differ:
            raise InputError(f"merge: the maps differ in {', '.join(differ)}")
        self._add(other.training_, other.n_scans_)
        self.updates_["merged_scans"] += other.n_scans_
        return self

    def repose(self, scans: Sequence[Scan], progress: Progress | None = None) -> GPOccupancyMap:
        """The map of the same scans with new poses or pose covariances (a pose graph closed a
        loop and moved them): ``scans`` are the map's scans, in their order. Their training
        points are made again; the tiles whose data are as they were keep their GPs, the others
        are refitted when next queried; the hyperparameters and the PLSC stay as fitted."""
        self._check_fitted()
        scans = list(scans)
        if len(scans) != self.n_scans_ or self.updates_.get("merged_scans", 0):
            raise InputError(
                f"repose: expected the map's {self.n_scans_} scans, got {len(scans)}"
                + (" (a merged map cannot be reposed)" if self.updates_.get("merged_scans") else "")
            )
        (training,) = training_point_sets(
            scans,
            np.zeros(len(scans), dtype=np.int64),
            progress=progress,
            check_spread=False,
            **self._point_settings(),
        )
        dirty = self.state_.replace(training)
        self.updates_["reposed"] = self.updates_.get("reposed", 0) + 1
        log.debug("map reposed: %d tiles to refit", len(dirty))
        return self

    def refresh(self) -> GPOccupancyMap:
        """Relearn the hyperparameters on the map's current fit regions, starting from the
        current ones (no restarts), and the PLSC on those regions' leave-one-out predictions;
        every cached tile GP is dropped. (A refresh on the ``refresh_every`` schedule of
        :meth:`update` calibrates the PLSC on the new scans instead, held out.)"""
        self._check_fitted()
        self._refresh(None)
        self.updates_["refreshed_at"].append(self.n_scans_)
        return self

    def _refresh(self, held_out: Sequence[Scan] | None) -> None:
        """:meth:`refresh`, with the PLSC calibrated on the predictions of the map as it is at
        the test points of ``held_out`` scans not in it yet (leave-one-out without them, with
        fewer than ``2 * CALIBRATION_EVERY`` of them, as :meth:`fit` decides, or when too few of
        their points lie near the map's data)."""
        rng = np.random.default_rng([self.random_state, self.n_scans_])
        regions = self._regions()
        calibration = refresh_calibration(self.training_, held_out, self.random_state)
        with single_blas_thread(), jitter_reported("GPOccupancyMap.refresh"):
            start = copy.deepcopy(self.kernel_)
            self._fit_hyperparameters(start, regions, rng, noise=self.noise_, n_restarts=0)
            self.classifier_, self.calibration_, self.variance_floor_ = calibrate(
                self, regions, calibration, rng
            )
        self.state_.forget()
        self.updates_["hyperparameters"] = "refreshed"

    def _point_settings(self) -> dict:
        return dict(
            free_spacing=self.free_spacing,
            free_offset=self.free_offset,
            near_hit_offsets=self.near_hit_offsets,
            free_noise_margin=self.free_noise_margin,
            free_far=getattr(self, "free_far", None),  # pickles saved before it: None
            merge_resolution=self._lattice(),
            workers=self.n_jobs,
        )

    def _add(self, training: TrainingSet, n_scans: int) -> None:
        """Add points of ``n_scans`` new scans (``scan`` counted from the first new scan)."""
        training = TrainingSet(
            training.mean,
            training.cov,
            training.y,
            training.scan + self.n_scans_,
            training.counts,
            training.weight,
        )
        dirty = self.state_.add(training)
        self.n_scans_ += int(n_scans)
        log.debug("%d scans added: %d tiles to refit", n_scans, len(dirty))

    def _new_state(self, training: TrainingSet) -> MapState:
        anchor = self.anchor_
        return MapState.build(
            training,
            tiling=Tiling(anchor, float(self.tile_size)),  # on the merge lattice
            margin=float(self.margin),
            merge_resolution=self._lattice(),
            anchor=anchor,
            seed=self.random_state,
            cache=int(self.tile_cache),
        )

    @property
    def training_(self) -> TrainingSet:
        """The map's training points (:attr:`state_`'s)."""
        return self.state_.training

    @property
    def tiling_(self) -> Tiling:
        return self.state_.tiling

    @property
    def priority_(self) -> np.ndarray:
        return self.state_.priority

    @property
    def tree_(self):
        """A KD-tree over the training points' means."""
        return self.state_.tree

    def _regions(self) -> list[tuple[TrainingSet, np.ndarray]]:
        """The fit regions' points (each capped as a tile is), in their regions' frames."""
        self.fit_regions_ = self._choose_regions()
        training, priority = self.training_, self.priority_
        regions = []
        dim = training.mean.shape[1]
        for region in self.fit_regions_:
            lo, hi = np.array(region[:dim]), np.array(region[dim:])
            centre = 0.5 * (lo + hi)
            idx = self.state_.inside(lo, hi)
            if idx.size == 0 or np.unique(training.y[idx]).size < 2:
                raise InputError(f"fit_region {region}: needs training points of both classes")
            keep = stratified_subsample(
                training.y[idx], priority[idx], self.max_points, self.max_hit_fraction
            )
            regions.append((training.subset(idx[keep]).shifted(centre), priority[idx[keep]]))
        return regions

    def _fit_hyperparameters(
        self,
        kernel: Kernel,
        regions: list[tuple[TrainingSet, np.ndarray]],
        rng,
        noise: float | None = None,
        n_restarts: int | None = None,
    ) -> None:
        """Hyperparameters shared by the fit regions (their marginal likelihoods add up),
        starting from ``kernel`` and ``noise`` (default: the constructor's)."""
        noise = self.noise if noise is None else noise
        if self.optimize:
            fit = []
            for r, priority in regions:  # the lowest priorities: a subset of the region's
                keep = stratified_subsample(
                    r.y, priority, int(self.fit_points), self.max_hit_fraction
                )
                fit.append((r.mean[keep], r.cov[keep], r.y[keep]))
            kernel, noise, lml = optimize_hyperparameters(
                kernel,
                noise,
                self.noise_bounds,
                fit,
                quadrature=GaussHermite(self.quadrature_points).for_kernel(kernel),
                n_restarts=self.n_restarts if n_restarts is None else n_restarts,
                rng=rng,
                n_jobs=int(self.n_jobs or 1),
            )
        else:
            noise, lml = float(noise), None
        self.kernel_, self.noise_, self.log_marginal_likelihood_ = kernel, noise, lml
        log.info("hyperparameters: %r, noise %.4g (lml %s)", kernel, noise, lml)

    def _check_params(self) -> None:
        for name in ("tile_size", "free_spacing"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name}: must be > 0, got {getattr(self, name)}")
        if self.margin < 0:
            raise InputError(f"margin: must be >= 0, got {self.margin}")
        if int(self.n_fit_regions) < 1:
            raise InputError(f"n_fit_regions: must be >= 1, got {self.n_fit_regions}")
        for name in ("max_points", "fit_points"):
            if int(getattr(self, name)) < 2:
                raise InputError(f"{name}: must be >= 2, got {getattr(self, name)}")
        if not 0 < self.max_hit_fraction <= 1:
            raise InputError(f"max_hit_fraction: must be in (0, 1], got {self.max_hit_fraction}")
        classify(np.zeros(0), self.free_threshold, self.occupied_threshold)  # validates
        free, res = self.free_merge_resolution, self.merge_resolution
        if free is not None:
            ratio = free / res if res else 0.0
            if not (ratio >= 1 and abs(ratio - round(ratio)) < 1e-9):
                raise InputError(
                    f"free_merge_resolution: must be a whole multiple of merge_resolution "
                    f"({res}), got {free}"
                )

    def _lattice(self) -> Lattice | None:
        """The merge lattice of the points: None, one cell size, or ``(hits, free)``."""
        res, free = self.merge_resolution, self.free_merge_resolution
        if res is None or free is None or free == res:
            return res
        return (float(res), float(free))

    def _choose_regions(self) -> list[tuple[float, ...]]:
        """The user's ``fit_region``, or the ``n_fit_regions`` windows of one tile plus margins,
        on the tile lattice, holding the most points of their rarer class (walls and free space
        together); each ``(x0, y0, x1, y1)``, in 3-D ``(x0, y0, z0, x1, y1, z1)``."""
        dim = self.training_.mean.shape[1]
        if self.fit_region is not None:
            region = tuple(float(v) for v in self.fit_region)
            if len(region) != 2 * dim or not all(region[dim + k] > region[k] for k in range(dim)):
                names = "x0, y0, x1, y1" if dim == 2 else "x0, y0, z0, x1, y1, z1"
                raise InputError(
                    f"fit_region: need ({names}) with each low below its high, "
                    f"got {self.fit_region}"
                )
            return [region]
        side = self.tile_size + 2 * self.margin
        cell = np.floor((self.training_.mean - self.tiling_.origin) / side).astype(np.int64)
        keys, inverse = unique_indices(cell)
        hits = np.bincount(inverse, weights=self.training_.y > 0, minlength=len(keys))
        free = np.bincount(inverse, minlength=len(keys)) - hits
        score = np.minimum(hits, free)
        best = np.argsort(-score, kind="stable")[: int(self.n_fit_regions)]
        best = best[score[best] > 0] if np.any(score[best] > 0) else best[:1]
        corners = self.tiling_.origin + keys[best] * side
        return [tuple(float(v) for v in (*c, *(c + side))) for c in corners]

    # -- prediction -----------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "classifier_"):
            raise NotFittedError("GPOccupancyMap is not fitted yet: call fit(scans) first")

    def _check_points(self, X: np.ndarray) -> np.ndarray:
        self._check_fitted()
        X = np.asarray(X, dtype=float)
        dim = self.dim_
        if X.ndim != 2 or X.shape[1] != dim:
            raise InputError(f"points: expected shape [M, {dim}] for a {dim}-D map, got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise InputError("points: contain NaN or inf")
        far = np.flatnonzero(np.any(np.abs(X) > MAX_COORDINATE, axis=1))
        if far.size:  # beyond any map: the kernels would overflow, not fail
            raise InputError(
                f"points: point {int(far[0])} at {X[far[0]].tolist()} is beyond "
                f"{MAX_COORDINATE:g} m of the map's origin (absurd coordinates; {far.size} such "
                "points)"
            )
        return X

    def tiles(self, X: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """The work units of a query at points ``X [M, 2]``: a list, in raster order, of
        ``(tile index [2], rows of X)`` for every tile whose GP contributes to some points.

        A point within :data:`gpom.core.tiling.BLEND` tile widths of a tile border is blended from
        the GPs of the tiles on both sides (up to four at a corner; :meth:`combine`), so a
        tile's rows are its own points and those of the blend band around it.
        Tiles are independent: each can be computed by :meth:`predict_tile` in any process, in
        any order, with the same result.
        """
        X = self._check_points(X)
        return self.tiling_.blend_groups(X)

    def tiles_grid(self, axes: list[np.ndarray], mask: np.ndarray) -> list:
        """:meth:`tiles` of the points of a grid that ``mask`` keeps (``axes`` and ``mask`` as
        :meth:`informed_grid` gives them; the points its true cells in row-major order), found
        on the axes (:meth:`gpom.core.tiling.Tiling.blend_groups_grid`): the same groups."""
        self._check_fitted()
        return self.tiling_.blend_groups_grid(axes, mask)

    def informed(self, X: np.ndarray) -> np.ndarray:
        """Whether each of points ``X`` lies where a tile with data takes part of its prediction
        and, in 3-D, within :data:`REACH_LENGTHS` of the kernel's length scales of a training
        point (``bool [M]``; :meth:`reach_cell`); elsewhere a 3-D raster takes the map's prior:
        latent mean 0 and the prior variance (:func:`~gpom.core.calibration.prior_variance`).
        A 3-D raster computes only these points (:func:`gpom.parallel.tile_query.predict_grid`)."""
        X = self._check_points(X)
        near = self.state_.near_data(self.tiling_.index_of(X))
        cell = self.reach_cell()
        if cell is not None and near.any():
            near[near] = self.state_.near_points(X[near], cell, REACH_STEPS)
        return near

    def informed_grid(self, axes: list[np.ndarray]) -> np.ndarray:
        """:meth:`informed` at every point of the grid with coordinates ``axes`` (``[x, y]``
        or ``[x, y, z]``), as ``bool [len(axes[-1]), ..., len(axes[0])]`` (row-major, the first
        axis fastest): the same answer, found per axis (the tiles of each coordinate, the
        reach's cells) instead of per point, as a raster's bands ask it."""
        self._check_fitted()
        axes = [np.asarray(a, dtype=float) for a in axes]
        if len(axes) != self.dim_:
            raise InputError(f"axes: expected {self.dim_} for a {self.dim_}-D map, got {len(axes)}")
        for a in axes:  # each coordinate checked as a point's would be (finite, not absurd)
            self._check_points(np.repeat(a[:, None], self.dim_, axis=1))
        origin, size = self.tiling_.origin, self.tiling_.size
        # each coordinate's tile index, as index_of computes it column by column
        index = [np.floor((a - origin[k]) / size).astype(np.int64) for k, a in enumerate(axes)]
        found = [np.unique(k, return_inverse=True) for k in index]
        tiles = np.stack(np.meshgrid(*(f[0] for f in found), indexing="ij"), axis=-1)
        near = self.state_.near_data(tiles.reshape(-1, self.dim_)).reshape(tiles.shape[:-1])
        near = near[np.ix_(*(f[1].ravel() for f in found))]  # [x, y, (z)]
        near = near.transpose(tuple(range(self.dim_ - 1, -1, -1)))
        cell = self.reach_cell()
        if cell is not None and near.any():
            near &= self.state_.near_grid(axes, cell, REACH_STEPS)
        return near

    def reach_cell(self) -> float | None:
        """The side [m] of the lattice on which a 3-D raster's reach is measured
        (:data:`REACH_LENGTHS` / :data:`REACH_STEPS` of the kernel's smallest length scale), or
        None: no reach (a planar map, a kernel without a length scale)."""
        scale = getattr(self.kernel_, "lengthscale", None)
        if self.dim_ != 3 or REACH_LENGTHS is None or scale is None:
            return None
        return float(REACH_LENGTHS * np.min(scale) / REACH_STEPS)

    def predict_tile(self, tile: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent mean and variance ``[M]`` of the GP of ``tile`` at points ``X``."""
        with single_blas_thread():
            mean, var, _ = self._predict_tile(np.asarray(tile), self._check_points(X))
        return mean, var

    def combine(
        self,
        X: np.ndarray,
        tiles: list[tuple[np.ndarray, np.ndarray]],
        results: list[tuple[np.ndarray, np.ndarray]],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Blend the tiles' predictions (``results[k]`` for ``tiles[k]``, as from :meth:`tiles`)
        into the latent mean and variance ``[M]`` at ``X``.

        Weights falling linearly across a band around each tile border make the blend
        continuous; the tiles' precisions add with those weights
        (:func:`gpom.core.tiling.blend`, a generalised product of experts). The sum runs in the
        order of ``tiles``, so the bits do not depend on where or when tiles were computed.
        """
        return self._blend(self._check_points(X), tiles, results)

    def _blend(self, X, tiles, results) -> tuple[np.ndarray, np.ndarray]:
        weights = [(rows, self.tiling_.blend_weights(X[rows], tile)) for tile, rows in tiles]
        return blend(len(X), weights, results)

    def _predict(self, X: np.ndarray, progress: Progress | None = None):
        return self._latent(self._check_points(X), progress)

    def _latent(self, X: np.ndarray, progress: Progress | None = None):
        """Latent mean, variance ``[M]`` at (checked) points ``X`` and the tiles' counts."""
        stats = dict(tiles=0, empty_tiles=0, single_class_tiles=0)
        groups = self.tiling_.blend_groups(X)
        results = []
        threads = min(int(self.n_jobs or 1), len(groups))
        # once, not per tile
        with single_blas_thread(), jitter_reported("GPOccupancyMap.predict") as jitter:
            if threads > 1:  # the kernels and LAPACK release the GIL: tiles on n_jobs threads

                def one(group):
                    with jitter_collected(jitter):
                        return self._predict_tile(group[0], X[group[1]])

                pool = ThreadPoolExecutor(threads, thread_name_prefix="gpom-tiles")
                done = pool.map(one, groups)
            else:
                pool, done = None, (self._predict_tile(t, X[rows]) for t, rows in groups)
            try:
                for t, (m, v, kind) in enumerate(done):  # in the groups' order: the same bits
                    results.append((m, v))
                    stats["tiles"] += 1
                    if kind:
                        stats[kind] += 1
                    if progress is not None:
                        progress(t + 1, len(groups))
            finally:
                if pool is not None:
                    pool.shutdown(cancel_futures=True)
        if stats["empty_tiles"]:
            log.info(
                "%d of %d tiles had no training data: prior predictions there",
                stats["empty_tiles"],
                stats["tiles"],
            )
        mean, var = self._blend(X, groups, results)
        return mean, var, stats

    def _predict_tile(self, tile: np.ndarray, X: np.ndarray):
        """Latent mean and variance of the query points ``X`` of one tile, in its local frame."""
        local = X - self.tiling_.centre(tile)
        gp, kind = self._tile_gp(tile, local)
        if gp is None:  # no data: the GP prior
            return np.zeros(len(X)), self.kernel_.diag(local), kind
        m, v = gp.predict(local)
        return m, v, kind

    def _tile_gp(self, tile: np.ndarray, at: np.ndarray | None = None) -> TileFit:
        """The fitted GP of ``tile`` (None without data) and what kind of tile it is; kept in
        the state's cache until the tile's data change. Given the query points ``at`` (the
        tile's frame), only the parts of a split tile that reach them are fitted: a point query
        fits the GPs it needs, a raster query all. A kept partial tree serves the queries it
        reaches, and grows the parts a later query needs."""
        state = self.state_
        found, base = state.cached(tile), None
        if found is not None:
            base = found.tree
            if base is None or base.complete or (at is not None and base.serves(at)):
                return found
        idx = state.neighbours(tile)
        training = self.training_
        if idx.size == 0:
            found = TileFit(None, "empty_tiles")
        else:
            y = training.y[idx]
            tree = build_tile_tree(
                training.mean[idx],
                training.cov[idx],
                y,
                self.priority_[idx],
                centre=self.tiling_.centre(tile),
                size=float(self.tile_size),
                margin=float(self.margin),
                kernel=self.kernel_,
                fit_gp=self._fit_gp,
                max_points=int(self.max_points),
                max_hit_fraction=self.max_hit_fraction,
                # models saved before split tiles keep one GP a tile
                split_points=getattr(self, "split_points", None),
                min_size=float(getattr(self, "min_tile_size", self.tile_size)),
                at=at,
                base=base,
            )
            found = TileFit(tree, "single_class_tiles" if y.min() == y.max() else None)
        size = 0 if found.tree is None else int(found.tree.nbytes)
        state.keep(tile, found, observations=float(training.weight[idx].sum()), nbytes=size)
        return found

    def _fit_gp(self, mean: np.ndarray, cov: np.ndarray, y: np.ndarray) -> LocalGP:
        """A tile's (or a part's) GP on points in its own frame, with the fitted kernel."""
        return LocalGP(self.kernel_, self.noise_, self.quadrature_).fit(mean, cov, y)

    def predict(self, X: np.ndarray, progress: Progress | None = None):
        """Latent GP mean and variance ``[M]`` at points ``X [M, 2]``."""
        mean, var, _ = self._predict(X, progress)
        return mean, var

    def proba_from_latent(self, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
        """Probability of occupancy from the latent mean and variance of :meth:`predict`."""
        self._check_fitted()
        return self.classifier_.predict_proba(mean, var)

    def predict_proba(self, X: np.ndarray, progress: Progress | None = None) -> np.ndarray:
        """Probability of occupancy ``[M]`` at points ``X [M, 2]``."""
        return self.proba_from_latent(*self.predict(X, progress))

    def classify(self, X: np.ndarray, progress: Progress | None = None) -> np.ndarray:
        """:class:`~gpom.core.classifier.Occupancy` codes ``[M]`` at points ``X [M, 2]``
        (:meth:`classes_from_latent`)."""
        return self.classes_from_latent(*self.predict(X, progress))

    def classes_from_latent(
        self,
        mean: np.ndarray,
        var: np.ndarray,
        thresholds: tuple[float, float] | None = None,
        proba: np.ndarray | None = None,
    ) -> np.ndarray:
        """:class:`~gpom.core.classifier.Occupancy` codes of latent means and variances: the
        probability against ``thresholds`` (default: the model's); in 3-D, unsure wherever the
        latent variance is :data:`UNSEEN_FLOOR` times what seen free space keeps
        (``variance_floor_``) or more (or :data:`UNSEEN_PRIOR` of the prior's, where less),
        whatever the probability: space no ray reached. ``proba``: their probability, where
        already computed (:meth:`proba_from_latent`)."""
        if thresholds is None:
            thresholds = (self.free_threshold, self.occupied_threshold)
        if proba is None:
            proba = self.proba_from_latent(mean, var)
        return self._classes(proba, var, thresholds)

    def _classes(self, proba: np.ndarray, var: np.ndarray, thresholds) -> np.ndarray:
        classes = classify(proba, *thresholds)
        floor = getattr(self, "variance_floor_", None)  # None: a model saved before the rule
        if self.dim_ == 3 and floor is not None and floor > 0:
            limit = min(UNSEEN_FLOOR * floor, UNSEEN_PRIOR * prior_variance(self))
            classes[np.asarray(var) >= limit] = Occupancy.UNSURE
        return classes

    @property
    def dim_(self) -> int:
        """The dimension of the map's space: 2 or 3 (its scans')."""
        return int(self.training_.mean.shape[1])

    def grid(
        self,
        bounds: tuple[float, ...] | None = None,
        resolution: float = 0.1,
        progress: Progress | None = None,
    ) -> OccupancyGrid:
        """Sample the map on a regular grid over ``bounds`` (``(x0, y0, x1, y1)``, in 3-D
        ``(x0, y0, z0, x1, y1, z1)``; default: the training data's extent) at any
        ``resolution``."""
        self._check_fitted()
        if bounds is None:
            lo, hi = self.training_.mean.min(axis=0), self.training_.mean.max(axis=0)
            bounds = (*lo, *hi)
        points, shape, origin = grid_points(bounds, resolution)
        mean, var, stats = self._predict(points, progress)
        return self.grid_from_latent(mean, var, shape, origin, resolution, info=stats)

    def grid_from_latent(
        self,
        mean: np.ndarray,
        var: np.ndarray,
        shape: tuple[int, int],
        origin: np.ndarray,
        resolution: float,
        thresholds: tuple[float, float] | None = None,
        info: dict | None = None,
    ) -> OccupancyGrid:
        """The :class:`OccupancyGrid` of latent means and variances ``[ny * nx]`` (row-major)
        on a grid of ``shape`` with lower-left corner ``origin``; ``thresholds`` default to the
        model's."""
        if thresholds is None:
            thresholds = (self.free_threshold, self.occupied_threshold)
        thresholds = (float(thresholds[0]), float(thresholds[1]))
        proba = self.proba_from_latent(mean, var)
        return OccupancyGrid(
            probability=proba.reshape(shape),
            variance=var.reshape(shape),
            mean=mean.reshape(shape),
            classes=self._classes(proba, var, thresholds).reshape(shape),
            origin=origin,
            resolution=float(resolution),
            thresholds=thresholds,
            info=info or {},
        )
