"""The comparison: a classic log-odds occupancy grid (Elfes) with a ray-traced inverse sensor model.

Each beam is sampled from the sensor every ``step`` metres (sub-cell, default a third of a cell)
up to its end. The cells the samples fall in are the cells the beam passed through: they get a
*free* update; the cell holding a hit gets an *occupied* update. A no-return reading (``inf`` or
``>= max_range``) frees cells up to the sensor's ``free_length`` (its ``no_return_range``) and
marks nothing occupied. Invalid beams (NaN,
negative, below ``min_range``) are skipped and counted.

Updates are applied scan by scan, as in OctoMap: within one scan a cell is updated at most once,
occupied if any beam of the scan ended in it, else free if any passed through it; after each scan
the log-odds are clamped to ``[l_min, l_max]``. Cells never observed keep log-odds 0 (p = 0.5).
The scan's pose *mean* is used (the grid has no notion of pose uncertainty).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from gpom.core.geometry import beam_points
from gpom.core.scan import Scan
from gpom.errors import InputError, NotFittedError

__all__ = ["GridProbability", "OccupancyGridMap"]

logger = logging.getLogger(__name__)


class GridProbability(NamedTuple):
    """A probability raster: ``probability [ny, nx]`` (row 0 at the lowest y), the lower-left
    corner ``origin (x0, y0)`` of cell ``[0, 0]`` and the cell size ``resolution`` [m]."""

    probability: np.ndarray
    origin: tuple[float, float]
    resolution: float


class OccupancyGridMap:
    """Log-odds occupancy grid built from scans by ray tracing.

    Parameters
    ----------
    resolution : cell size [m].
    l_occ : log-odds added to a cell a beam ends in (> 0); 0.85 ~ p 0.7.
    l_free : log-odds added to a cell a beam passes through (< 0); -0.4 ~ p 0.4.
    l_min, l_max : clamping bounds of the log-odds (``l_min < 0 < l_max``).
    step : spacing of the samples along a beam [m]; default ``resolution / 3``.
    chunk_samples : how many beam samples to hold in memory at once.

    Attributes (after ``fit``)
    --------------------------
    log_odds_ : ``[ny, nx]``.
    observed_ : ``bool [ny, nx]``, cells updated at least once.
    origin_ : ``(x0, y0)`` of cell ``[0, 0]``'s lower-left corner.
    bounds_ : ``(x0, y0, x1, y1)`` of the grid's outer edges.
    n_scans_, n_beams_, n_hits_, n_max_range_, n_invalid_ : counts of what was integrated.
    """

    def __init__(
        self,
        resolution: float = 0.1,
        l_occ: float = 0.85,
        l_free: float = -0.4,
        l_min: float = -5.0,
        l_max: float = 5.0,
        step: float | None = None,
        chunk_samples: int = 2_000_000,
    ) -> None:
        self.resolution = resolution
        self.l_occ = l_occ
        self.l_free = l_free
        self.l_min = l_min
        self.l_max = l_max
        self.step = step
        self.chunk_samples = chunk_samples

    # ------------------------------------------------------------------ fitting
    def _check_params(self) -> float:
        res = float(self.resolution)
        if not (np.isfinite(res) and res > 0):
            raise InputError(f"resolution: must be finite and > 0, got {self.resolution}")
        if not self.l_occ > 0:
            raise InputError(f"l_occ: must be > 0, got {self.l_occ}")
        if not self.l_free < 0:
            raise InputError(f"l_free: must be < 0, got {self.l_free}")
        if not self.l_min < 0 < self.l_max:
            raise InputError(f"l_min/l_max: need l_min < 0 < l_max, got {self.l_min}, {self.l_max}")
        step = res / 3.0 if self.step is None else float(self.step)
        if not (np.isfinite(step) and step > 0):
            raise InputError(f"step: must be finite and > 0, got {self.step}")
        if int(self.chunk_samples) < 1:
            raise InputError(f"chunk_samples: must be >= 1, got {self.chunk_samples}")
        return step

    def fit(
        self,
        scans: Sequence[Scan],
        bounds: tuple[float, float, float, float] | None = None,
    ) -> OccupancyGridMap:
        """Integrate ``scans`` into a fresh grid.

        Parameters
        ----------
        scans : the scans (their pose means are used).
        bounds : ``(x0, y0, x1, y1)`` of the grid; default: the box holding every sensor position
            and beam end point (hits and max-range ends), snapped outwards to the resolution.
            Beam samples outside the grid are dropped.
        """
        step = self._check_params()
        res = float(self.resolution)
        scans = list(scans)
        if not scans:
            raise InputError("scans: need at least one scan")
        for i, scan in enumerate(scans):
            if not isinstance(scan, Scan):
                raise InputError(f"scans[{i}]: expected a Scan, got {type(scan)}")

        # every valid beam of every scan: sensor position, world angle, length, hit flag
        sx, sy, ang, length, is_hit, scan_of = [], [], [], [], [], []
        n_invalid = 0
        for i, scan in enumerate(scans):
            valid = scan.valid_mask()
            n_invalid += int(valid.size - valid.sum())
            r = scan.ranges[valid]
            hit = r < scan.sensor.max_range
            mount = np.asarray(scan.sensor.mount)
            origin = beam_points(scan.pose, mount, 0.0, 0.0)
            sx.append(np.full(r.size, origin[0]))
            sy.append(np.full(r.size, origin[1]))
            ang.append(scan.pose[2] + mount[2] + scan.bearings[valid])
            length.append(np.where(hit, r, scan.sensor.free_length))
            is_hit.append(hit)
            scan_of.append(np.full(r.size, i, dtype=np.intp))
        sx, sy, ang, length = (np.concatenate(a) for a in (sx, sy, ang, length))
        is_hit, scan_of = np.concatenate(is_hit), np.concatenate(scan_of)
        cos, sin = np.cos(ang), np.sin(ang)

        if bounds is None:
            ex, ey = sx + length * cos, sy + length * sin
            xs = np.concatenate([sx, ex, [scan.pose[0] for scan in scans]])
            ys = np.concatenate([sy, ey, [scan.pose[1] for scan in scans]])
            x0 = np.floor(xs.min() / res) * res
            y0 = np.floor(ys.min() / res) * res
            x1 = (np.floor(xs.max() / res) + 1) * res
            y1 = (np.floor(ys.max() / res) + 1) * res
        else:
            x0, y0, x1, y1 = (float(b) for b in bounds)
            if not (np.isfinite([x0, y0, x1, y1]).all() and x1 > x0 and y1 > y0):
                raise InputError(f"bounds: need finite x0 < x1 and y0 < y1, got {bounds}")
        nx = max(1, int(np.ceil((x1 - x0) / res - 1e-9)))
        ny = max(1, int(np.ceil((y1 - y0) / res - 1e-9)))
        n_cells = nx * ny
        log_odds = np.zeros(n_cells)
        observed = np.zeros(n_cells, dtype=bool)
        delta = np.zeros(n_cells)  # scratch: this scan's update per cell

        # samples per beam: t = min(k * step, length), k = 0 .. ceil(length / step)
        n_samp = np.ceil(length / step).astype(np.intp) + 1
        # chunk boundaries at scan boundaries, each holding <= chunk_samples samples if possible
        scan_starts = np.searchsorted(scan_of, np.arange(len(scans) + 1))
        samp_cum = np.concatenate([[0], np.cumsum(n_samp)])
        scan_samp = samp_cum[scan_starts]
        chunk = int(self.chunk_samples)
        s = 0
        while s < len(scans):
            e = int(np.searchsorted(scan_samp, scan_samp[s] + chunk, side="right")) - 1
            e = max(e, s + 1)
            b0, b1 = scan_starts[s], scan_starts[e]
            self._integrate(
                slice(b0, b1),
                scan_of,
                sx,
                sy,
                cos,
                sin,
                length,
                is_hit,
                n_samp,
                step,
                (x0, y0, nx, ny),
                log_odds,
                observed,
                delta,
            )
            s = e

        self.log_odds_ = log_odds.reshape(ny, nx)
        self.observed_ = observed.reshape(ny, nx)
        self.origin_ = (float(x0), float(y0))
        self.bounds_ = (float(x0), float(y0), float(x0 + nx * res), float(y0 + ny * res))
        self.shape_ = (ny, nx)
        self.n_scans_ = len(scans)
        self.n_beams_ = int(sum(scan.n_beams for scan in scans))
        self.n_hits_ = int(is_hit.sum())
        self.n_max_range_ = int(is_hit.size - is_hit.sum())
        self.n_invalid_ = n_invalid
        if n_invalid:
            logger.info("skipped %d invalid beams (NaN, negative or below min_range)", n_invalid)
        logger.debug(
            "grid %dx%d at %.3g m from %d scans: %.1f%% of cells observed",
            ny,
            nx,
            res,
            len(scans),
            100.0 * observed.mean(),
        )
        return self

    def _integrate(
        self,
        beams: slice,
        scan_of: np.ndarray,
        sx: np.ndarray,
        sy: np.ndarray,
        cos: np.ndarray,
        sin: np.ndarray,
        length: np.ndarray,
        is_hit: np.ndarray,
        n_samp: np.ndarray,
        step: float,
        grid: tuple[float, float, int, int],
        log_odds: np.ndarray,
        observed: np.ndarray,
        delta: np.ndarray,
    ) -> None:
        """Apply the updates of the beams in ``beams`` (whole scans), scan by scan, in place."""
        x0, y0, nx, ny = grid
        res = float(self.resolution)
        ns = n_samp[beams]
        if ns.size == 0:
            return
        beam = np.repeat(np.arange(beams.start, beams.stop), ns)
        first = np.repeat(np.cumsum(ns) - ns, ns)
        k = np.arange(beam.size) - first
        t = np.minimum(k * step, length[beam])
        cx = np.floor((sx[beam] + t * cos[beam] - x0) / res)
        cy = np.floor((sy[beam] + t * sin[beam] - y0) / res)
        inside = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
        cell = np.where(inside, cy * nx + cx, -1).astype(np.intp)
        last = k == ns[beam - beams.start] - 1
        occ = last & is_hit[beam] & inside
        free = inside & ~(last & is_hit[beam])
        scan_ids = scan_of[beam]
        bounds = np.flatnonzero(np.diff(scan_ids)) + 1
        for lo, hi in zip(
            np.concatenate([[0], bounds]), np.concatenate([bounds, [beam.size]]), strict=True
        ):
            f_cells = cell[lo:hi][free[lo:hi]]
            o_cells = cell[lo:hi][occ[lo:hi]]
            delta[f_cells] = self.l_free
            delta[o_cells] = self.l_occ  # occupied wins within a scan
            touched = np.concatenate([f_cells, o_cells])
            # duplicates in `touched` all write the same value: each cell is updated once
            log_odds[touched] = np.clip(log_odds[touched] + delta[touched], self.l_min, self.l_max)
            observed[touched] = True
            delta[touched] = 0.0

    # ------------------------------------------------------------------ prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "log_odds_"):
            raise NotFittedError("OccupancyGridMap: call fit(scans) first")

    def predict_log_odds(self, points: np.ndarray) -> np.ndarray:
        """Log-odds at ``points [N, 2]`` -> ``[N]``; 0 outside the grid."""
        self._check_fitted()
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise InputError(f"points: expected shape [N, 2], got {pts.shape}")
        ny, nx = self.shape_
        res = float(self.resolution)
        with np.errstate(invalid="ignore"):
            ix = np.floor((pts[:, 0] - self.origin_[0]) / res)
            iy = np.floor((pts[:, 1] - self.origin_[1]) / res)
            inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        out = np.zeros(pts.shape[0])
        out[inside] = self.log_odds_[iy[inside].astype(np.intp), ix[inside].astype(np.intp)]
        return out

    def predict_proba(self, points: np.ndarray) -> np.ndarray:
        """Probability of occupancy at ``points [N, 2]`` -> ``[N]``; 0.5 outside the grid."""
        return _sigmoid(self.predict_log_odds(points))

    def probability_grid(self) -> GridProbability:
        """The whole map: ``(probability [ny, nx], origin, resolution)``."""
        self._check_fitted()
        return GridProbability(_sigmoid(self.log_odds_), self.origin_, float(self.resolution))


def _sigmoid(log_odds: np.ndarray) -> np.ndarray:
    """``p = 1 / (1 + exp(-l))``, exactly 0.5 where ``l == 0``."""
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(log_odds, dtype=float)))
