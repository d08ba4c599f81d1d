"""A 2D laser range finder simulated against a :class:`~gpom.sim.worlds.World` raster.

- :func:`cast_rays`: exact grid traversal (Amanatides & Woo, 1987), vectorised over all rays: the
  range is the distance to the boundary of the first occupied cell the ray enters.
- :func:`poses_along`: poses every ``spacing`` metres along a polyline, heading along it.
- :func:`simulate_scans`: noisy :class:`~gpom.core.scan.Scan` objects from true poses.
- :class:`SensingRegime` and the named regimes :data:`DENSE`, :data:`SPARSE` (the street) and
  :data:`TWO_PLATFORM_REGIMES` (the two-platform yard).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from gpom.core.geometry import beam_points, wrap_angle
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError
from gpom.sim.worlds import World

__all__ = [
    "DENSE",
    "REGIMES",
    "SPARSE",
    "TWO_PLATFORM_REGIMES",
    "SensingRegime",
    "cast_rays",
    "poses_along",
    "simulate_scans",
]

logger = logging.getLogger(__name__)

_FREE, _OCC, _OUT = 0, 1, 2


def _as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def cast_rays(
    world: World,
    origins: np.ndarray,
    angles: np.ndarray,
    max_range: float,
    *,
    return_labels: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Range to the first occupied cell along each ray, ``inf`` if none within ``max_range``.

    Exact traversal of the raster's cells (Amanatides & Woo): the result is the distance from
    the origin to where the ray enters the first occupied cell (``0`` for an origin inside one).
    Space outside the raster is free.

    Parameters
    ----------
    world : the world to cast in.
    origins : ray origins ``[N, 2]`` (or ``[2]``, shared by all rays).
    angles : ray directions in the world frame ``[N]`` [rad].
    max_range : hits farther than this are reported as ``inf`` [m].
    return_labels : also return the class of the cell each ray hit
        (:meth:`~gpom.sim.worlds.World.label_raster`), ``int64 [N]``, ``-1`` for no hit.

    Returns
    -------
    ranges : ``[N]`` (the same with or without ``return_labels``).
    labels : ``[N]``, with ``return_labels`` only.
    """
    angles = np.atleast_1d(np.asarray(angles, dtype=float))
    if angles.ndim != 1 or not np.all(np.isfinite(angles)):
        raise InputError(f"angles: expected finite [N], got shape {angles.shape}")
    n = angles.size
    origins = np.asarray(origins, dtype=float)
    if origins.shape == (2,):
        origins = np.broadcast_to(origins, (n, 2))
    if origins.shape != (n, 2) or not np.all(np.isfinite(origins)):
        raise InputError(f"origins: expected finite [{n}, 2], got shape {origins.shape}")
    max_range = float(max_range)
    if not max_range > 0:
        raise InputError(f"max_range: must be > 0, got {max_range}")
    ranges = np.full(n, np.inf)
    hit_labels = np.full(n, -1, dtype=np.int64) if return_labels else None
    if n == 0:
        return (ranges, hit_labels) if return_labels else ranges

    ny, nx = world.shape
    res = world.resolution
    ox, oy = world.origin
    px, py = origins[:, 0], origins[:, 1]
    dx, dy = np.cos(angles), np.sin(angles)
    # exact zeros (angle 0, pi...) would divide by zero; a tiny direction never steps that way
    dx = np.where(dx == 0.0, 1e-300, dx)
    dy = np.where(dy == 0.0, 1e-300, dy)

    # clip to the raster's box (slab test)
    with np.errstate(over="ignore", invalid="ignore"):
        tx_a, tx_b = (ox - px) / dx, (ox + nx * res - px) / dx
        ty_a, ty_b = (oy - py) / dy, (oy + ny * res - py) / dy
    t_lo = np.maximum(np.minimum(tx_a, tx_b), np.minimum(ty_a, ty_b))
    t_hi = np.minimum(np.maximum(tx_a, tx_b), np.maximum(ty_a, ty_b))
    t0 = np.maximum(t_lo, 0.0)
    live = (t_hi > t0) & (t0 <= max_range)
    ids = np.flatnonzero(live)
    px, py, dx, dy, t0 = px[ids], py[ids], dx[ids], dy[ids], t0[ids]

    ix = np.clip(np.floor((px + t0 * dx - ox) / res), 0, nx - 1).astype(np.intp)
    iy = np.clip(np.floor((py + t0 * dy - oy) / res), 0, ny - 1).astype(np.intp)
    step_x = np.where(dx > 0, 1, -1)
    step_y = np.where(dy > 0, 1, -1)
    with np.errstate(over="ignore"):
        t_max_x = (ox + (ix + (step_x > 0)) * res - px) / dx
        t_max_y = (oy + (iy + (step_y > 0)) * res - py) / dy
        t_dx = res / np.abs(dx)
        t_dy = res / np.abs(dy)
    # padded raster: a ring of _OUT cells ends the traversal without bounds checks
    grid = np.full((ny + 2, nx + 2), _OUT, dtype=np.uint8)
    grid[1:-1, 1:-1] = world.occupied
    grid = grid.ravel()
    stride = nx + 2
    idx = (iy + 1) * stride + (ix + 1)
    d_idx_x = step_x
    d_idx_y = step_y * stride
    t_cur = t0

    while ids.size:
        v = grid[idx]
        beyond = t_cur > max_range
        hit = (v == _OCC) & ~beyond
        if hit.any():
            ranges[ids[hit]] = t_cur[hit]
            if return_labels:  # the hit cell's class (label_raster's rule: at least 1)
                row, col = np.divmod(idx[hit], stride)
                if world.labels is None:
                    hit_labels[ids[hit]] = 1
                else:
                    hit_labels[ids[hit]] = np.maximum(world.labels[row - 1, col - 1], 1)
        done = (v != _FREE) | beyond
        if done.any():
            keep = ~done
            ids, idx, t_cur = ids[keep], idx[keep], t_cur[keep]
            t_max_x, t_max_y, t_dx, t_dy = t_max_x[keep], t_max_y[keep], t_dx[keep], t_dy[keep]
            d_idx_x, d_idx_y = d_idx_x[keep], d_idx_y[keep]
        # one cell step: cross the nearer of the next x or y boundary
        go_x = t_max_x < t_max_y
        t_cur = np.where(go_x, t_max_x, t_max_y)
        idx = idx + np.where(go_x, d_idx_x, d_idx_y)
        t_max_x = t_max_x + np.where(go_x, t_dx, 0.0)
        t_max_y = t_max_y + np.where(go_x, 0.0, t_dy)
    return (ranges, hit_labels) if return_labels else ranges


def poses_along(path: np.ndarray, spacing: float) -> np.ndarray:
    """Poses every ``spacing`` metres of arc length along a polyline, heading along it.

    The first pose is at the path's start; the last is the last one at most the path's length
    along it. A pose exactly on a vertex takes the heading of the segment leaving it.

    Parameters
    ----------
    path : polyline ``[K, 2]``, ``K >= 2``; repeated vertices are ignored.
    spacing : arc length between poses [m].

    Returns
    -------
    poses : ``[M, 3]`` of ``(x, y, theta)``.
    """
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 2 or not np.all(np.isfinite(path)):
        raise InputError(f"path: expected finite [K>=2, 2], got shape {path.shape}")
    spacing = float(spacing)
    if not (np.isfinite(spacing) and spacing > 0):
        raise InputError(f"spacing: must be finite and > 0, got {spacing}")
    seg = np.diff(path, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    keep = length > 1e-12
    if not keep.any():
        raise InputError("path: has zero length")
    start, seg, length = path[:-1][keep], seg[keep], length[keep]
    cum = np.concatenate([[0.0], np.cumsum(length)])
    s = np.arange(0.0, cum[-1] + 1e-9 * max(1.0, cum[-1]), spacing)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(length) - 1)
    u = (s - cum[k]) / length[k]
    xy = start[k] + u[:, None] * seg[k]
    heading = np.arctan2(seg[k, 1], seg[k, 0])
    return np.column_stack([xy, heading])


def _bearings(n_beams: int, fov: float) -> np.ndarray:
    if int(n_beams) != n_beams or n_beams < 1:
        raise InputError(f"n_beams: must be a positive integer, got {n_beams}")
    if not (np.isfinite(fov) and 0 <= fov <= 2 * np.pi + 1e-12):
        raise InputError(f"fov: must be in [0, 2 pi] radians, got {fov}")
    if n_beams == 1:
        return np.zeros(1)
    full_circle = fov >= 2 * np.pi - 1e-12
    return np.linspace(-fov / 2, fov / 2, int(n_beams), endpoint=not full_circle)


def _cov_sqrt(cov: np.ndarray) -> np.ndarray:
    """Square roots ``L`` (``L L^T = cov``) of PSD, possibly singular, ``cov [..., 3, 3]``."""
    w, v = np.linalg.eigh(cov)
    return v * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


def simulate_scans(
    world: World,
    poses: np.ndarray,
    sensor: SensorModel,
    n_beams: int,
    fov: float,
    pose_noise_cov: np.ndarray | None = None,
    rng: np.random.Generator | int | None = 0,
    timestamps: np.ndarray | None = None,
) -> list[Scan]:
    """Simulate one scan per true pose.

    Beams are spread evenly over ``fov`` (both ends included; a full circle excludes the
    duplicate). Each beam physically travels along its nominal bearing plus
    ``N(0, sensor.bearing_std^2)`` noise, but is reported at the nominal bearing; its range is the
    true range plus ``N(0, sensor.range_std^2)``, clipped at 0. Beams that hit nothing, or whose
    noisy range is at or beyond ``sensor.max_range``, read ``inf``. The mapper is *told* a pose
    drawn from ``N(true pose, pose_noise_cov)`` (heading wrapped) and that covariance, in
    ``Scan.pose_cov``. ``Scan.labels`` holds the semantic truth of each hit, the class of the cell
    its beam hit (:meth:`~gpom.sim.worlds.World.label_raster`; 1 everywhere in a world without
    classes), and ``-1`` for each no-return beam.

    Parameters
    ----------
    world : the world to scan.
    poses : true robot poses ``[M, 3]``.
    sensor : the sensor model (noise, range limits, mounting pose on the robot).
    n_beams : beams per scan.
    fov : field of view [rad].
    pose_noise_cov : ``[3, 3]`` or per scan ``[M, 3, 3]``; ``None`` = exactly known poses.
    rng : a Generator or a seed (``None``: fresh entropy, not reproducible).
    timestamps : ``[M]`` seconds; default the scan index.

    Returns
    -------
    scans : list of ``M`` :class:`~gpom.core.scan.Scan`.
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim == 1 and poses.shape == (3,):
        poses = poses[None]
    if poses.ndim != 2 or poses.shape[1] != 3 or not np.all(np.isfinite(poses)):
        raise InputError(f"poses: expected finite [M, 3], got shape {poses.shape}")
    if not isinstance(sensor, SensorModel):
        raise InputError(f"sensor: expected a SensorModel, got {type(sensor)}")
    m = poses.shape[0]
    bearings = _bearings(n_beams, fov)
    nb = bearings.size
    if pose_noise_cov is None:
        covs = np.zeros((m, 3, 3))
    else:
        cov = np.asarray(pose_noise_cov, dtype=float)
        if cov.shape == (3, 3):
            cov = np.broadcast_to(cov, (m, 3, 3))
        if cov.shape != (m, 3, 3):
            raise InputError(f"pose_noise_cov: expected [3, 3] or [{m}, 3, 3], got {cov.shape}")
        covs = np.array(cov)
    if timestamps is None:
        stamps = np.arange(m, dtype=float)
    else:
        stamps = np.asarray(timestamps, dtype=float)
        if stamps.shape != (m,):
            raise InputError(f"timestamps: expected [{m}], got {stamps.shape}")
    gen = _as_rng(rng)
    bearing_noise = gen.normal(0.0, 1.0, size=(m, nb)) * sensor.bearing_std
    range_noise = gen.normal(0.0, 1.0, size=(m, nb)) * sensor.range_std
    pose_noise = gen.normal(0.0, 1.0, size=(m, 3))

    origins = beam_points(poses, np.asarray(sensor.mount), 0.0, 0.0)  # [M, 2]
    angles = poses[:, 2:3] + sensor.mount[2] + bearings[None, :] + bearing_noise  # [M, nb]
    reach = sensor.max_range + 5.0 * sensor.range_std
    true, classes = cast_rays(
        world, np.repeat(origins, nb, axis=0), angles.ravel(), reach, return_labels=True
    )
    true, classes = true.reshape(m, nb), classes.reshape(m, nb)
    with np.errstate(invalid="ignore"):
        noisy = np.maximum(true + range_noise, 0.0)
        noisy[~np.isfinite(true) | (noisy >= sensor.max_range)] = np.inf
    classes[~np.isfinite(noisy)] = -1

    told = poses.copy()
    if pose_noise_cov is not None:
        told += np.einsum("mij,mj->mi", _cov_sqrt(covs), pose_noise)
        told[:, 2] = wrap_angle(told[:, 2])
    scans = [
        Scan(
            pose=told[i],
            ranges=noisy[i],
            bearings=bearings.copy(),
            pose_cov=covs[i],
            sensor=sensor,
            timestamp=stamps[i],
            labels=classes[i],
        )
        for i in range(m)
    ]
    logger.debug(
        "simulated %d scans x %d beams in %s (%.1f%% hits)",
        m,
        nb,
        world.name,
        100.0 * np.isfinite(noisy).mean() if noisy.size else 0.0,
    )
    return scans


@dataclass(frozen=True)
class SensingRegime:
    """How a platform scans: pose spacing along its path, beams, field of view, range, noise.

    Parameters
    ----------
    name : a label (also the default sensor name).
    spacing : path length between scans [m].
    n_beams : beams per scan, spread over ``fov`` with both ends included.
    fov : field of view [rad].
    max_range : the sensor's maximum range [m].
    range_std, bearing_std : default noise of the sensor [m], [rad].
    """

    name: str
    spacing: float
    n_beams: int
    fov: float
    max_range: float
    range_std: float = 0.0
    bearing_std: float = 0.0

    def bearings(self) -> np.ndarray:
        """Beam bearings in the sensor frame ``[n_beams]`` [rad]."""
        return _bearings(self.n_beams, self.fov)

    def sensor(self, **overrides) -> SensorModel:
        """The :class:`SensorModel` of this regime; keyword arguments override its fields."""
        kwargs = {
            "range_std": self.range_std,
            "bearing_std": self.bearing_std,
            "max_range": self.max_range,
            "name": self.name,
        }
        kwargs.update(overrides)
        return SensorModel(**kwargs)

    def poses(self, path: np.ndarray) -> np.ndarray:
        """True poses along ``path [K, 2]`` every :attr:`spacing` metres, ``[M, 3]``."""
        return poses_along(path, self.spacing)

    def simulate(
        self,
        world: World,
        path: np.ndarray | str,
        pose_noise_cov: np.ndarray | None = None,
        rng: np.random.Generator | int | None = 0,
        sensor: SensorModel | None = None,
    ) -> list[Scan]:
        """Scans along ``path`` (a polyline ``[K, 2]`` or the name of one of ``world.paths``)."""
        if isinstance(path, str):
            if path not in world.paths:
                raise InputError(f"path: {path!r} is not one of {sorted(world.paths)}")
            path = world.paths[path]
        return simulate_scans(
            world,
            self.poses(path),
            self.sensor() if sensor is None else sensor,
            self.n_beams,
            self.fov,
            pose_noise_cov=pose_noise_cov,
            rng=rng,
        )


#: Street, dense: a scan every 1 m of path, 181 beams over 180 degrees, 30 m max range.
DENSE = SensingRegime("dense", spacing=1.0, n_beams=181, fov=np.pi, max_range=30.0)
#: Street, sparse: a scan every 4 m, 46 beams over 180 degrees (one per 4 degrees), 15 m range.
SPARSE = SensingRegime("sparse", spacing=4.0, n_beams=46, fov=np.pi, max_range=15.0)
#: The street regimes by name.
REGIMES: dict[str, SensingRegime] = {"dense": DENSE, "sparse": SPARSE}
#: Two-platform yard: a slow platform with an accurate range finder (a scan every 1 m, 1 cm
#: noise) and a fast one with a very noisy one (a scan every 4 m, 0.5 m and ~0.6 degree noise).
TWO_PLATFORM_REGIMES: dict[str, SensingRegime] = {
    "platform_1": SensingRegime(
        "platform_1", spacing=1.0, n_beams=181, fov=np.pi, max_range=15.0, range_std=0.01
    ),
    "platform_2": SensingRegime(
        "platform_2",
        spacing=4.0,
        n_beams=91,
        fov=np.pi,
        max_range=15.0,
        range_std=0.5,
        bearing_std=0.01,
    ),
}
