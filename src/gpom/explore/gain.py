"""What a scan from a pose would tell: beam mutual information and expected variance reduction.

Both are pure functions of the map raster (:class:`~gpom.explore.raster.MapRaster`); nothing is
observed. A scan is ``n_beams`` beams from the pose over the field of view ``fov``; each beam is
sampled every ``step`` metres (default half a cell) out to ``max_range``, and the cells the samples
fall in, in order and each once, are the cells the beam passes (a beam through a cell corner may
skip a cell: the sampling is not an exact traversal). The cell holding the sensor is skipped (the
robot stands on it). Cells outside the raster have probability ``outside`` (default 0.5: unknown,
as :meth:`gpom.core.grid.OccupancyGrid.probability_at` answers); ``outside=None`` ends beams at the
raster's edge.

**Beam mutual information** (:func:`beam_information`): the Shannon mutual information between
the map cells ``m_1..m_n`` a beam passes (independent, ``P(m_i occupied) = o_i``) and its range
``z``, in the closed form of FSMI (Zhang, Henderson, Sze & Karaman, "FSMI: Fast computation of
Shannon mutual information for information-theoretic mapping", ICRA 2019 / IJRR 2020, Theorem 1;
the same quantity range_mi's ``grid_mi`` computes, Henderson, Sze & Karaman, "An efficient and
continuous approach to information-theoretic exploration", ICRA 2020) with the delta (step) noise
model: the measurement names the first occupied cell ``j`` (``e_j``), or none (max range).
Let ``r_i = o_i / (1 - o_i)`` and ::

    P(e_j) = o_j prod_{l<j} (1 - o_l),              P(e_none) = prod_{l<=n} (1 - o_l)
    f(delta, r) = log((r + 1) / (r + 1/delta)) - log(delta) / (r delta + 1)
    C_j = f(delta_occ, r_j) + sum_{l<j} f(delta_emp, r_l),  C_none = sum_{l<=n} f(delta_emp, r_l)
    I(M; Z) = sum_j P(e_j) C_j + P(e_none) C_none

``f(delta, r)`` is the Kullback-Leibler divergence of a cell updated by the inverse sensor model
(odds times ``delta``) from the cell before. FSMI uses finite ``delta_occ > 1 > delta_emp > 0``
(an inverse sensor model); the defaults here are its limit, the perfect sensor
(``delta_occ = inf``, ``delta_emp = 0``), where ``C_j = -log P(e_j)`` and the sum is exactly
``H(Z) - H(Z | M) = H(Z)`` (tested against enumerating all ``2^n`` maps). A scan's information is
the sum over its beams (beams treated as independent, as FSMI does; cells near the sensor, which
several beams pass, count once per beam). Natural log: nats.

**Variance reduction** (:func:`variance_reduction`), the GP map's own measure, a documented
approximation: a beam *observes* cell ``i`` with the probability that it reaches it,
``v_i = prod_{l<i} (1 - o_l)`` (the cell stops the beam or lets it pass; either way it is seen);
a cell several beams reach is seen with the largest of their ``v_i`` (the beams of one scan share
their occluders). Only a cell's latent variance ``s_i^2`` above ``floor`` can be removed,
``u_i = max(s_i^2 - floor, 0)`` (``floor`` default 0; ``"free"``: :func:`variance_floor`, the
median variance of the cells classified free). An observed cell's ``u_i`` drops as one noisy
observation of it would drop it, ``u_i -> u_i sigma^2 / (u_i + sigma^2)``
(``sigma^2 = noise_variance``, default 0: to zero), ignoring the GP's correlations between cells.
The gain is ``sum_i max_beams(v_i) * u_i^2 / (u_i + sigma^2)``; with ``measure="entropy"`` it is
``sum_i max_beams(v_i) * H_b(o_i)`` (the binary entropy of ``p``, nats), which needs no variance
(the log-odds grid has none).

Why a floor: gpom's GP merges repeated observations of one place into one point with the noise of
a single observation (:func:`gpom.core.training.merge`), so a cell already seen keeps the variance
its neighbourhood's points leave however often it is seen again. Without the floor, that variance,
small in each cell but spread over every room seen, outweighs a distant unexplored room
(``docs/explore.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpom.errors import InputError
from gpom.explore.raster import MapRaster, as_raster

__all__ = [
    "GainSurface",
    "beam_cells",
    "beam_information",
    "information_surface",
    "scan_information",
    "variance_floor",
    "variance_reduction",
]

#: Samples (poses x beams x steps) handled at a time.
_CHUNK = 1 << 19

_TWO_PI = 2.0 * np.pi


def _kl_gain(o: np.ndarray, delta: float) -> np.ndarray:
    """FSMI's ``f(delta, r)`` with ``r = o / (1 - o)``, written in ``o`` (limits exact)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if np.isinf(delta):
            return -np.log(o)
        if delta == 0.0:
            return -np.log1p(-o)
        d = 1.0 - o + o * delta
        return -np.log(d) + (o * delta / d) * np.log(delta)


def beam_information(
    probabilities: np.ndarray, delta_occ: float = np.inf, delta_emp: float = 0.0
) -> np.ndarray:
    """Mutual information [nats] between the cells along a beam and its range (FSMI, delta noise).

    Parameters
    ----------
    probabilities : occupancy probabilities ``[..., n]`` of the cells the beam passes, nearest
        first. A cell of probability 0 adds nothing (padding).
    delta_occ, delta_emp : FSMI's inverse sensor model: a hit multiplies a cell's odds by
        ``delta_occ`` (> 1), a pass by ``delta_emp`` (< 1). Default: the perfect sensor
        (``inf``, ``0``), where the result is ``H(Z)``, the exact Shannon MI.

    Returns
    -------
    mutual information ``[...]``: ``sum_j P(e_j) C_j + P(e_none) C_none`` (module docstring).
    """
    o = np.asarray(probabilities, dtype=float)
    if o.ndim == 0 or not np.all((o >= 0.0) & (o <= 1.0)):
        raise InputError("probabilities: expected [..., n] values in [0, 1]")
    if not (delta_occ >= 1.0 and 0.0 <= delta_emp <= 1.0):
        raise InputError(
            f"need delta_occ >= 1 and 0 <= delta_emp <= 1, got {delta_occ}, {delta_emp}"
        )
    with np.errstate(divide="ignore"):
        log_free = np.log1p(-o)
    zeros = np.zeros(o.shape[:-1] + (1,))
    log_reach = np.concatenate([zeros, np.cumsum(log_free, axis=-1)], axis=-1)  # [..., n+1]
    reach = np.exp(log_reach)
    p_hit = o * reach[..., :-1]
    f_emp = _kl_gain(o, delta_emp)
    f_emp = np.where(o == 0.0, 0.0, f_emp)
    f_occ = _kl_gain(o, delta_occ)
    with np.errstate(invalid="ignore"):
        passed = np.concatenate([zeros, np.cumsum(f_emp, axis=-1)], axis=-1)
        c_hit = f_occ + passed[..., :-1]
        hit_terms = np.where(p_hit > 0.0, p_hit * c_hit, 0.0)
        p_none = reach[..., -1]
        none_term = np.where(p_none > 0.0, p_none * passed[..., -1], 0.0)
    return hit_terms.sum(axis=-1) + none_term


def _angles(heading: np.ndarray, n_beams: int, fov: float) -> np.ndarray:
    """Beam directions ``[P, B]``: evenly round the circle, or over ``fov`` centred on the
    heading."""
    if fov >= _TWO_PI - 1e-12:
        rel = np.arange(n_beams) * (_TWO_PI / n_beams)
    elif n_beams == 1:
        rel = np.zeros(1)
    else:
        rel = np.linspace(-0.5 * fov, 0.5 * fov, n_beams)
    return heading[:, None] + rel[None, :]


def _poses(pose) -> tuple[np.ndarray, bool]:
    p = np.asarray(pose, dtype=float)
    single = p.ndim == 1
    p = np.atleast_2d(p)
    if p.ndim != 2 or p.shape[1] not in (2, 3) or not np.all(np.isfinite(p)):
        raise InputError(f"pose: expected (x, y[, theta]) or [N, 2|3] finite, got {p.shape}")
    if p.shape[1] == 2:
        p = np.column_stack([p, np.zeros(len(p))])
    return p, single


def _check_scan(n_beams: int, max_range: float, fov: float) -> None:
    if int(n_beams) < 1:
        raise InputError(f"n_beams: must be >= 1, got {n_beams}")
    if not (np.isfinite(max_range) and max_range > 0):
        raise InputError(f"max_range: must be finite and > 0, got {max_range}")
    if not (0 < fov <= _TWO_PI + 1e-12):
        raise InputError(f"fov: must lie in (0, 2 pi], got {fov}")


def beam_cells(
    raster: MapRaster,
    poses: np.ndarray,
    n_beams: int,
    max_range: float,
    fov: float = _TWO_PI,
    step: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cells each beam passes, in order, each once.

    Parameters
    ----------
    raster : the map.
    poses : ``[P, 3]`` (x, y, heading).
    n_beams, max_range, fov, step : the scan (module docstring).

    Returns
    -------
    flat : flat cell index ``int [P, B, K]`` into the raster (``-1`` for a sample outside it).
    new : ``bool [P, B, K]``: the sample enters a cell the beam has not passed yet (and not the
        sensor's own cell).
    inside : ``bool [P, B, K]``: the sample lies on the raster.
    """
    res = raster.resolution
    step = 0.5 * res if step is None else float(step)
    if not step > 0:
        raise InputError(f"step: must be > 0, got {step}")
    n_steps = max(1, int(np.ceil(max_range / step - 1e-9)))
    dist = (np.arange(n_steps) + 0.5) * step
    ang = _angles(poses[:, 2], int(n_beams), fov)  # [P, B]
    x = poses[:, 0, None, None] + np.cos(ang)[..., None] * dist  # [P, B, K]
    y = poses[:, 1, None, None] + np.sin(ang)[..., None] * dist
    ix = np.floor((x - raster.origin[0]) / res).astype(np.int64)
    iy = np.floor((y - raster.origin[1]) / res).astype(np.int64)
    ny, nx = raster.shape
    inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    own_x = np.floor((poses[:, 0] - raster.origin[0]) / res).astype(np.int64)[:, None, None]
    own_y = np.floor((poses[:, 1] - raster.origin[1]) / res).astype(np.int64)[:, None, None]
    moved = np.ones(ix.shape, dtype=bool)
    moved[..., 1:] = (ix[..., 1:] != ix[..., :-1]) | (iy[..., 1:] != iy[..., :-1])
    new = moved & ~((ix == own_x) & (iy == own_y))
    flat = np.where(inside, iy * nx + ix, -1)
    return flat, new, inside


def _along(raster_p: np.ndarray, flat, new, inside, outside: float | None) -> np.ndarray:
    """Probabilities along the beams ``[P, B, K]``: 0 where a sample adds no new cell."""
    vals = raster_p.ravel()[np.where(inside, flat, 0)]
    out_val = 0.0 if outside is None else float(outside)
    return np.where(new, np.where(inside, vals, out_val), 0.0)


def _prepare(map_, clear_free: bool, outside: float | None) -> tuple[MapRaster, np.ndarray]:
    raster = as_raster(map_)
    if outside is not None and not 0.0 <= outside <= 1.0:
        raise InputError(f"outside: must lie in [0, 1] or be None, got {outside}")
    p = raster.probability
    if clear_free:
        p = np.where(raster.free, 0.0, p)
    return raster, p


def _chunks(n_poses: int, n_beams: int, max_range: float, step: float) -> int:
    per_pose = n_beams * (max_range / step + 2)
    return max(1, int(_CHUNK // per_pose))


def scan_information(
    map_,
    pose,
    n_beams: int = 36,
    max_range: float = 10.0,
    *,
    fov: float = _TWO_PI,
    delta_occ: float = np.inf,
    delta_emp: float = 0.0,
    outside: float | None = 0.5,
    step: float | None = None,
    clear_free: bool = False,
) -> float | np.ndarray:
    """Mutual information [nats] between the map and a scan from ``pose``: the sum over its beams
    of :func:`beam_information`.

    Parameters
    ----------
    map_ : any map :func:`~gpom.explore.raster.as_raster` takes.
    pose : ``(x, y[, heading])``, or ``[N, 2|3]`` poses.
    n_beams, max_range, fov : the scan: ``n_beams`` directions evenly round the circle
        (``fov = 2 pi``) or over ``fov`` centred on the heading; range in metres.
    delta_occ, delta_emp : :func:`beam_information`'s sensor model.
    outside : probability of cells outside the raster; None ends beams at its edge.
    step : sampling step along a beam [m] (default half a cell).
    clear_free : count cells classified free as empty (``p = 0``): a planning choice, not the
        map's MI.

    Returns
    -------
    float for one pose, ``[N]`` for several.
    """
    _check_scan(n_beams, max_range, fov)
    raster, p = _prepare(map_, clear_free, outside)
    poses, single = _poses(pose)
    step_ = 0.5 * raster.resolution if step is None else float(step)
    chunk = _chunks(len(poses), n_beams, max_range, step_)
    out = np.empty(len(poses))
    for a in range(0, len(poses), chunk):
        flat, new, inside = beam_cells(raster, poses[a : a + chunk], n_beams, max_range, fov, step)
        o = _along(p, flat, new, inside, outside)
        out[a : a + chunk] = beam_information(o, delta_occ, delta_emp).sum(axis=1)
    return float(out[0]) if single else out


def binary_entropy(p: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -(p * np.log(p) + (1.0 - p) * np.log1p(-p))
    return np.nan_to_num(h, nan=0.0)


def variance_reduction(
    map_,
    pose,
    n_beams: int = 36,
    max_range: float = 10.0,
    *,
    fov: float = _TWO_PI,
    measure: str = "variance",
    noise_variance: float = 0.0,
    floor: float | str = 0.0,
    outside: float | None = 0.5,
    step: float | None = None,
    clear_free: bool = False,
) -> float | np.ndarray:
    """Expected reduction of the map's summed variance (or entropy) by a scan from ``pose``.

    The module docstring gives the approximation: ``sum_i max_beams(v_i) * u_i^2 / (u_i +
    noise_variance)``, ``u_i = max(s_i^2 - floor, 0)``, over the raster cells the scan's beams
    pass, ``v_i`` the probability that a beam reaches cell ``i``. Cells outside the raster add
    nothing (they still block beams with probability ``outside``).

    Parameters
    ----------
    map_ : any map :func:`~gpom.explore.raster.as_raster` takes; ``measure="variance"`` needs its
        variance (an :class:`~gpom.core.grid.OccupancyGrid` has it).
    pose : ``(x, y[, heading])``, or ``[N, 2|3]`` poses.
    n_beams, max_range, fov, outside, step, clear_free : as :func:`scan_information`.
    measure : ``"variance"`` (latent variance, its units) or ``"entropy"`` (binary entropy of
        ``p``, nats).
    noise_variance : variance of one observation of a cell's latent (0: an observed cell's
        removable variance drops to zero).
    floor : latent variance a scan cannot remove (``measure="variance"``): a number, or
        ``"free"``, :func:`variance_floor` of the map.

    Returns
    -------
    float for one pose, ``[N]`` for several.
    """
    _check_scan(n_beams, max_range, fov)
    raster, p = _prepare(map_, clear_free, outside)
    if measure == "variance":
        if raster.variance is None:
            raise InputError("variance_reduction: the map has no variance; use measure='entropy'")
        if not noise_variance >= 0:
            raise InputError(f"noise_variance: must be >= 0, got {noise_variance}")
        low = variance_floor(raster) if isinstance(floor, str) and floor == "free" else floor
        if isinstance(low, str) or not (np.isfinite(low) and low >= 0):
            raise InputError(f"floor: expected a variance >= 0 or 'free', got {floor!r}")
        u = np.maximum(raster.variance - float(low), 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            weight = np.where(u > 0, u * u / (u + noise_variance), 0.0)
    elif measure == "entropy":
        weight = binary_entropy(raster.probability)
    else:
        raise InputError(f"measure: expected 'variance' or 'entropy', got {measure!r}")
    weight = weight.ravel()
    poses, single = _poses(pose)
    step_ = 0.5 * raster.resolution if step is None else float(step)
    chunk = _chunks(len(poses), n_beams, max_range, step_)
    n_cells = raster.probability.size
    out = np.zeros(len(poses))
    for a in range(0, len(poses), chunk):
        flat, new, inside = beam_cells(raster, poses[a : a + chunk], n_beams, max_range, fov, step)
        o = _along(p, flat, new, inside, outside)
        with np.errstate(divide="ignore"):
            log_free = np.log1p(-o)
        before = np.cumsum(log_free, axis=-1)[..., :-1]  # log P(reach) before each sample's cell
        reach = np.exp(np.concatenate([np.zeros(before.shape[:-1] + (1,)), before], axis=-1))
        seen = new & inside & (reach > 0)
        pose_idx = np.broadcast_to(np.arange(flat.shape[0])[:, None, None], flat.shape)[seen]
        key = pose_idx.astype(np.int64) * n_cells + flat[seen]
        vis = reach[seen]
        if key.size == 0:
            continue
        order = np.argsort(key, kind="stable")
        key, vis = key[order], vis[order]
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        vmax = np.maximum.reduceat(vis, starts)
        ukey = key[starts]
        gains = vmax * weight[ukey % n_cells]
        out[a : a + chunk] = np.bincount(ukey // n_cells, weights=gains, minlength=flat.shape[0])
    return float(out[0]) if single else out


def variance_floor(map_) -> float:
    """The latent variance a scan cannot remove from a map: the median variance of its cells
    classified free (0 if none is).

    A free cell has been seen (its class is decided), so its variance is what the observations
    leave there; seeing it again leaves about the same (:func:`variance_reduction`'s ``floor``).
    """
    raster = as_raster(map_)
    if raster.variance is None:
        raise InputError("variance_floor: the map has no variance")
    free = raster.free
    return float(np.median(np.maximum(raster.variance[free], 0.0))) if free.any() else 0.0


@dataclass(frozen=True)
class GainSurface:
    """A gain evaluated at free cells of a raster.

    Attributes
    ----------
    values : ``[ny, nx]``, the gain at evaluated cells, NaN elsewhere.
    rows, cols : the evaluated cells ``int [N]``.
    gains : their gains ``[N]``.
    origin, resolution : the raster's.
    """

    values: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    gains: np.ndarray
    origin: tuple[float, float]
    resolution: float


def information_surface(
    map_,
    n_beams: int = 36,
    max_range: float = 10.0,
    stride: int = 1,
    *,
    gain: str = "mi",
    **kwargs,
) -> GainSurface:
    """A gain at every ``stride``-th free cell (in rows and columns), like range_mi's
    ``grid_mi``: the dense picture of where a scan would tell most.

    Parameters
    ----------
    map_ : any map :func:`~gpom.explore.raster.as_raster` takes.
    n_beams, max_range : the scan (360 degrees unless ``fov`` is passed).
    stride : evaluate cells whose row and column are multiples of ``stride``.
    gain : ``"mi"`` (:func:`scan_information`), ``"variance"`` or ``"entropy"``
        (:func:`variance_reduction` with that measure).
    kwargs : passed on to the gain function.
    """
    if int(stride) < 1:
        raise InputError(f"stride: must be >= 1, got {stride}")
    raster = as_raster(map_)
    free = raster.free
    sel = np.zeros_like(free)
    sel[:: int(stride), :: int(stride)] = True
    rows, cols = np.nonzero(free & sel)
    poses = raster.centre(rows, cols).reshape(-1, 2)
    if gain == "mi":
        g = scan_information(raster, poses, n_beams, max_range, **kwargs)
    elif gain in ("variance", "entropy"):
        g = variance_reduction(raster, poses, n_beams, max_range, measure=gain, **kwargs)
    else:
        raise InputError(f"gain: expected 'mi', 'variance' or 'entropy', got {gain!r}")
    g = np.atleast_1d(np.asarray(g, dtype=float))
    values = np.full(raster.shape, np.nan)
    values[rows, cols] = g
    return GainSurface(values, rows, cols, g, raster.origin, raster.resolution)
