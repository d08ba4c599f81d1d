"""Range scans and the sensor models of the platforms that took them.

A :class:`Scan` is one sweep of a 2D range finder: the robot's pose (mean and 3x3 covariance) in
the world frame, and the beams' ranges and bearings in the sensor frame. The :class:`SensorModel`
of the platform gives the noise of each beam, the sensor's mounting pose on the robot and its
range limits. Scans from several platforms, each with its own sensor model, can be mixed freely.

Conventions: poses are ``(x, y, theta)`` with theta in radians; bearings are measured in the
sensor frame, counter-clockwise from its x axis; ranges in metres. A range that is ``inf`` or at
least ``max_range`` is a *no-return* reading (no echo: no hit, free space along the beam up to
the sensor's ``no_return_range``, by default ``max_range``); a range that is NaN, negative or below
``min_range`` is *invalid* and is dropped (and counted) when training points are built.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gpom.errors import InputError

__all__ = ["Scan", "SensorModel"]


def _check_cov(cov: np.ndarray, shape: tuple[int, int], name: str) -> np.ndarray:
    cov = np.asarray(cov, dtype=float)
    if cov.shape != shape:
        raise InputError(f"{name}: expected shape {shape}, got {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise InputError(f"{name}: contains NaN or inf")
    if not np.allclose(cov, cov.T, rtol=1e-8, atol=1e-12):
        raise InputError(f"{name}: not symmetric")
    eig_min = np.linalg.eigvalsh(cov).min()
    if eig_min < -1e-10 * max(1.0, np.abs(cov).max()):
        raise InputError(f"{name}: not positive semi-definite (smallest eigenvalue {eig_min:.3g})")
    return cov


@dataclass(frozen=True)
class SensorModel:
    """Noise and geometry of one platform's range finder.

    Parameters
    ----------
    range_std : standard deviation of a range reading [m].
    bearing_std : standard deviation of a beam's bearing [rad].
    max_range : readings at or beyond this range are no-return readings (no hit) [m].
    min_range : readings below this range are invalid [m].
    no_return_range : a no-return reading is free space up to this range [m] (Cartographer's
        ``missing_data_ray_length``, octomap_server's ``max_range``); None: up to ``max_range``.
        A real laser's no-echo reading says little beyond a few metres (glass, black or
        grazing surfaces return nothing either), so the log readers set it; a simulated sensor
        that sees everything within ``max_range`` keeps None.
    mount : the sensor's pose ``(x, y, theta)`` in the robot frame.
    name : a label for the platform (shown in logs and figures).
    """

    range_std: float = 0.01
    bearing_std: float = 0.0
    max_range: float = 30.0
    min_range: float = 0.0
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "laser"
    no_return_range: float | None = None

    @property
    def free_length(self) -> float:
        """How far a no-return reading is free space [m]: ``no_return_range`` (at most
        ``max_range``), or ``max_range``."""
        if self.no_return_range is None:
            return float(self.max_range)
        return float(min(self.no_return_range, self.max_range))

    def __post_init__(self) -> None:
        for fname in ("range_std", "bearing_std", "max_range", "min_range"):
            value = getattr(self, fname)
            if not np.isfinite(value) or value < 0:
                raise InputError(f"SensorModel.{fname}: must be finite and >= 0, got {value}")
        if self.max_range <= self.min_range:
            raise InputError(
                f"SensorModel.max_range: must exceed min_range ({self.min_range}), "
                f"got {self.max_range}"
            )
        if self.no_return_range is not None and not (
            np.isfinite(self.no_return_range) and self.no_return_range >= 0
        ):
            raise InputError(
                "SensorModel.no_return_range: must be finite and >= 0 or None, "
                f"got {self.no_return_range}"
            )
        mount = tuple(float(v) for v in self.mount)
        if len(mount) != 3 or not all(np.isfinite(mount)):
            raise InputError(f"SensorModel.mount: expected 3 finite numbers, got {self.mount}")
        object.__setattr__(self, "mount", mount)


@dataclass(frozen=True, eq=False)
class Scan:
    """One laser scan with an uncertain pose.

    Parameters
    ----------
    pose : robot pose mean ``(x, y, theta)`` in the world frame, shape ``[3]``.
    ranges : measured ranges, shape ``[n]`` (``inf`` = no return; see module notes).
    bearings : beam bearings in the sensor frame, shape ``[n]``.
    pose_cov : covariance of the pose, shape ``[3, 3]``; zeros for an exactly known pose.
    sensor : the sensor model of the platform that took the scan.
    timestamp : seconds, optional.
    """

    pose: np.ndarray
    ranges: np.ndarray
    bearings: np.ndarray
    pose_cov: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    sensor: SensorModel = field(default_factory=SensorModel)
    timestamp: float | None = None

    def __post_init__(self) -> None:
        pose = np.asarray(self.pose, dtype=float)
        if pose.shape != (3,):
            raise InputError(f"Scan.pose: expected shape (3,), got {pose.shape}")
        if not np.all(np.isfinite(pose)):
            raise InputError(f"Scan.pose: contains NaN or inf: {pose}")
        ranges = np.asarray(self.ranges, dtype=float)
        bearings = np.asarray(self.bearings, dtype=float)
        if ranges.ndim != 1 or bearings.ndim != 1:
            raise InputError(
                f"Scan.ranges/bearings: expected 1-D arrays, got shapes {ranges.shape} "
                f"and {bearings.shape}"
            )
        if ranges.shape != bearings.shape:
            raise InputError(
                f"Scan.ranges/bearings: lengths differ ({ranges.size} ranges, "
                f"{bearings.size} bearings)"
            )
        if not np.all(np.isfinite(bearings)):
            raise InputError("Scan.bearings: contains NaN or inf")
        if not isinstance(self.sensor, SensorModel):
            raise InputError(f"Scan.sensor: expected a SensorModel, got {type(self.sensor)}")
        pose_cov = _check_cov(self.pose_cov, (3, 3), "Scan.pose_cov")
        object.__setattr__(self, "pose", pose)
        object.__setattr__(self, "ranges", ranges)
        object.__setattr__(self, "bearings", bearings)
        object.__setattr__(self, "pose_cov", pose_cov)
        if self.timestamp is not None:
            object.__setattr__(self, "timestamp", float(self.timestamp))

    @property
    def n_beams(self) -> int:
        """Number of beams in the scan."""
        return int(self.ranges.size)

    def valid_mask(self) -> np.ndarray:
        """Beams that carry information: finite or max-range, and not below ``min_range``."""
        r = self.ranges
        with np.errstate(invalid="ignore"):
            return ~np.isnan(r) & (r >= self.sensor.min_range) & (r >= 0)

    def hit_mask(self) -> np.ndarray:
        """Valid beams that hit something (range below ``max_range``)."""
        with np.errstate(invalid="ignore"):
            return self.valid_mask() & (self.ranges < self.sensor.max_range)
