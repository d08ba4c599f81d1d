"""Range scans and the sensor models of the platforms that took them.

A :class:`Scan` is one sweep of a range finder: the robot's pose (mean and covariance) in the
world frame, and the beams' ranges and directions in the sensor frame. A 2-D scan (a planar
laser) has a pose ``(x, y, theta)`` with a 3x3 covariance and one bearing per beam; a 3-D scan
(a LiDAR or depth camera's point cloud) has a pose ``(x, y, z, roll, pitch, yaw)`` with a 6x6
covariance and an ``(azimuth, elevation)`` per beam. The pose's length says which
(:attr:`Scan.dim`), and every step after the scan reads the dimension from its data. The
:class:`SensorModel` of the platform gives the noise of each beam, the sensor's mounting pose on
the robot and its range limits. Scans from several platforms, each with its own sensor model,
can be mixed freely.

Conventions: poses are ``(x, y, theta)`` with theta in radians, or ``(x, y, z, roll, pitch,
yaw)`` (:func:`gpom.core.geometry.rotation_matrix`); bearings are measured in the sensor frame,
counter-clockwise from its x axis, elevations up from its x-y plane; ranges in metres. A range
that is ``inf`` or at least ``max_range`` is a *no-return* reading (no echo: no hit, free space
along the beam up to the sensor's ``no_return_range``, by default ``max_range``); a range that
is NaN, negative or below ``min_range`` is *invalid* and is dropped (and counted) when training
points are built.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gpom.core.geometry import embed_pose
from gpom.errors import InputError

__all__ = ["Scan", "SensorModel", "sensor_replacer"]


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


def _check_labels(labels: np.ndarray, n: int) -> np.ndarray:
    raw = np.asarray(labels)
    if raw.shape != (n,):
        raise InputError(f"Scan.labels: expected shape ({n},) (one per beam), got {raw.shape}")
    if raw.dtype.kind in "iu":
        if raw.dtype.kind == "u" and raw.size and raw.max() > np.iinfo(np.int64).max:
            raise InputError("Scan.labels: a class id beyond the int64 range")
        return raw.astype(np.int64)
    if raw.dtype.kind == "f" and np.all(np.isfinite(raw)) and np.all(raw == np.round(raw)):
        return raw.astype(np.int64)
    raise InputError(f"Scan.labels: expected integer class ids, got dtype {raw.dtype}")


def _check_probabilities(probabilities: np.ndarray, n: int) -> np.ndarray:
    p = np.asarray(probabilities, dtype=float)
    if p.ndim != 2 or p.shape[0] != n or p.shape[1] < 1:
        raise InputError(
            f"Scan.label_probabilities: expected shape ({n}, K) (one row per beam), got {p.shape}"
        )
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise InputError("Scan.label_probabilities: NaN, inf or negative values")
    sums = p.sum(axis=1)
    if not np.allclose(sums, 1.0, rtol=0.0, atol=1e-6):
        k = int(np.argmax(np.abs(sums - 1.0)))
        raise InputError(f"Scan.label_probabilities: row {k} sums to {sums[k]:.9g}, not 1")
    return p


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
    mount : the sensor's pose in the robot frame: ``(x, y, theta)``, or
        ``(x, y, z, roll, pitch, yaw)`` for 3-D scans (a 3-entry mount on a 3-D scan is
        ``(x, y, 0, 0, 0, theta)``).
    name : a label for the platform (shown in logs and figures).
    """

    range_std: float = 0.01
    bearing_std: float = 0.0
    max_range: float = 30.0
    min_range: float = 0.0
    mount: tuple[float, ...] = (0.0, 0.0, 0.0)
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
        if len(mount) not in (3, 6) or not all(np.isfinite(mount)):
            raise InputError(f"SensorModel.mount: expected 3 or 6 finite numbers, got {self.mount}")
        object.__setattr__(self, "mount", mount)


@dataclass(frozen=True, eq=False)
class Scan:
    """One laser scan with an uncertain pose.

    Parameters
    ----------
    pose : robot pose mean in the world frame: ``(x, y, theta)`` ``[3]`` (2-D), or
        ``(x, y, z, roll, pitch, yaw)`` ``[6]`` (3-D).
    ranges : measured ranges, shape ``[n]`` (``inf`` = no return; see module notes).
    bearings : beam directions in the sensor frame: bearings ``[n]`` (2-D), or
        ``(azimuth, elevation)`` ``[n, 2]`` (3-D).
    pose_cov : covariance of the pose, ``[3, 3]`` or ``[6, 6]``; zeros for an exactly known
        pose (the default).
    sensor : the sensor model of the platform that took the scan.
    timestamp : seconds, optional.
    labels : each beam's class id as the data give it (``int64`` ``[n]``), or None.
    label_probabilities : each beam's class probabilities ``[n, K]`` (rows sum to 1), or None.
    """

    pose: np.ndarray
    ranges: np.ndarray
    bearings: np.ndarray
    pose_cov: np.ndarray | None = None
    sensor: SensorModel = field(default_factory=SensorModel)
    timestamp: float | None = None
    labels: np.ndarray | None = None
    label_probabilities: np.ndarray | None = None

    def __post_init__(self) -> None:
        pose = np.asarray(self.pose, dtype=float)
        if pose.shape not in ((3,), (6,)):
            raise InputError(
                f"Scan.pose: expected shape (3,) (x, y, theta) or (6,) "
                f"(x, y, z, roll, pitch, yaw), got {pose.shape}"
            )
        n_pose = pose.size
        if not np.all(np.isfinite(pose)):
            raise InputError(f"Scan.pose: contains NaN or inf: {pose}")
        ranges = np.asarray(self.ranges, dtype=float)
        bearings = np.asarray(self.bearings, dtype=float)
        if n_pose == 6 and bearings.ndim == 1 and bearings.size == 0:
            bearings = bearings.reshape(0, 2)
        want = 1 if n_pose == 3 else 2
        if ranges.ndim != 1 or bearings.ndim != want or (want == 2 and bearings.shape[1] != 2):
            shape = "[n]" if want == 1 else "[n, 2] (azimuth, elevation)"
            raise InputError(
                f"Scan.ranges/bearings: expected ranges [n] and bearings {shape} for a "
                f"{'2' if want == 1 else '3'}-D pose, got shapes {ranges.shape} and "
                f"{bearings.shape}"
            )
        if ranges.shape[0] != bearings.shape[0]:
            raise InputError(
                f"Scan.ranges/bearings: lengths differ ({ranges.size} ranges, "
                f"{bearings.shape[0]} bearings)"
            )
        if not np.all(np.isfinite(bearings)):
            raise InputError("Scan.bearings: contains NaN or inf")
        if not isinstance(self.sensor, SensorModel):
            raise InputError(f"Scan.sensor: expected a SensorModel, got {type(self.sensor)}")
        if n_pose == 3 and len(self.sensor.mount) == 6:
            raise InputError(
                f"Scan.sensor.mount: a 3-D mount {self.sensor.mount} on a 2-D scan (pose "
                "(x, y, theta)); give the scan a 6-entry pose"
            )
        pose_cov = np.zeros((n_pose, n_pose)) if self.pose_cov is None else self.pose_cov
        pose_cov = _check_cov(pose_cov, (n_pose, n_pose), "Scan.pose_cov")
        object.__setattr__(self, "pose", pose)
        object.__setattr__(self, "ranges", ranges)
        object.__setattr__(self, "bearings", bearings)
        object.__setattr__(self, "pose_cov", pose_cov)
        if self.timestamp is not None:
            object.__setattr__(self, "timestamp", float(self.timestamp))
        if self.labels is not None:
            object.__setattr__(self, "labels", _check_labels(self.labels, ranges.size))
        if self.label_probabilities is not None:
            probs = _check_probabilities(self.label_probabilities, ranges.size)
            object.__setattr__(self, "label_probabilities", probs)

    @property
    def dim(self) -> int:
        """The dimension of the space the scan maps: 2 or 3."""
        return 2 if self.pose.size == 3 else 3

    @property
    def mount(self) -> np.ndarray:
        """The sensor's mounting pose on the robot, as a pose of the scan's dimension."""
        return embed_pose(np.asarray(self.sensor.mount, dtype=float), self.dim)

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


def sensor_replacer(changes: dict[str, Any]) -> Callable[[SensorModel], SensorModel]:
    """``new(sensor)``: the sensor model with ``changes``, made once per sensor (scans of one
    platform keep sharing one model)."""
    made: dict[int, SensorModel] = {}

    def new(sensor: SensorModel) -> SensorModel:
        if id(sensor) not in made:
            try:
                made[id(sensor)] = replace(sensor, **changes)
            except InputError as exc:
                raise InputError(f"sensor: {exc}") from None
        return made[id(sensor)]

    return new
