"""The class labels a segmentation network would give the simulated scans: a seeded confusion model.

The simulators label every hit with the true class of what its beam hit (``Scan.labels``;
``-1`` for a beam with no return). :func:`noisy_labels` turns those into what a network's
per-point segmentation gives: each hit's label is *swapped* (replaced by a wrong class) with
probability

``p = clip(base + range_slope * min(r / max_range, 1) + boundary * b, 0, max_swap)``

with ``r`` the beam's range, ``max_range`` its sensor's, and ``b`` 1 for a beam *on a class
boundary* (:func:`boundary_beams`: a neighbouring beam hit another class), else 0. The defaults
give 10 % at the sensor, 20 % at its far range and 15 points more on a boundary. The wrong label
is drawn from the true class's *confusion neighbourhood*, the classes a network mistakes it for,
with their weights: one table per world family (:data:`FAMILIES`: a wall for a door frame, a
building for a vehicle, the floor for the ramp...). A class with no neighbourhood is never
swapped.

With ``probabilities=True`` each scan also gets ``label_probabilities [n, K]``, the columns the
classes sorted by id, rows summing to 1, like a network's softmax output: the noisy label ``l``
gets ``1 - p`` (the beam's chance of keeping its true label), the other classes share ``p`` in
proportion to how often each is mistaken *for* ``l`` (their neighbourhood weight of ``l``; if none
is, ``l``'s own neighbourhood), and every entry is then mixed with ``floor / K`` (no class is
ever certain to be absent). The top class is the noisy label (``max_swap < 0.5`` ensures it).
"Calibrated-ish": the top probability is exactly the chance the beam was left alone; it is the
chance the label is right where swaps into ``l`` are about as common as swaps out of it. Beams
with no hit get a uniform row.

Everything is a pure function of the scans and the seed: the same seed gives the same labels.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from gpom.core.geometry import directions
from gpom.core.scan import Scan
from gpom.errors import InputError
from gpom.sim.floorplans import FLOORPLAN_CLASSES, FLOORPLAN_CONFUSION
from gpom.sim.rooms3d import ROOMS_CLASSES, ROOMS_CONFUSION
from gpom.sim.streets import STREET_CLASSES, STREET_CONFUSION
from gpom.sim.worlds import YARD_CLASSES, YARD_CONFUSION

__all__ = ["FAMILIES", "boundary_beams", "noisy_labels", "swap_probabilities"]

#: Each world family's class table and confusion neighbourhoods: ``name -> (classes, confusion)``
#: (``floorplan``: :func:`~gpom.sim.floorplans.floor_plan`; ``street``: :func:`~gpom.sim.streets.
#: street` and :func:`~gpom.sim.streets.town`; ``yard``: :func:`~gpom.sim.worlds.two_platform`;
#: ``rooms``: :func:`~gpom.sim.rooms3d.rooms`).
FAMILIES: dict[str, tuple[dict[int, str], dict[int, dict[int, float]]]] = {
    "floorplan": (FLOORPLAN_CLASSES, FLOORPLAN_CONFUSION),
    "street": (STREET_CLASSES, STREET_CONFUSION),
    "yard": (YARD_CLASSES, YARD_CONFUSION),
    "rooms": (ROOMS_CLASSES, ROOMS_CONFUSION),
}

#: Neighbours a 3-D beam is compared with for :func:`boundary_beams`: its nearest directions.
NEIGHBOURS_3D = 4


def _as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def _neighbours(bearings: np.ndarray) -> np.ndarray:
    """Indices ``[n, k]`` of each beam's neighbouring beams (``-1``: none)."""
    n = bearings.shape[0]
    if n < 2:
        return np.full((n, 1), -1, dtype=np.intp)
    if bearings.ndim == 1:  # planar: the next beam either side in bearing order
        order = np.argsort(bearings, kind="stable")
        prev = np.full(n, -1, dtype=np.intp)
        nxt = np.full(n, -1, dtype=np.intp)
        prev[order[1:]], nxt[order[:-1]] = order[:-1], order[1:]
        sorted_b = bearings[order]
        steps = np.diff(sorted_b)
        gap = sorted_b[0] + 2 * np.pi - sorted_b[-1]  # across the back of a full circle
        if gap <= 1.5 * np.median(steps) + 1e-12:
            prev[order[0]], nxt[order[-1]] = order[-1], order[0]
        return np.column_stack([prev, nxt])
    k = min(NEIGHBOURS_3D, n - 1)
    _, idx = cKDTree(directions(bearings)).query(directions(bearings), k=k + 1)
    return np.asarray(idx[:, 1:], dtype=np.intp)


def boundary_beams(scan: Scan, *, cache: dict | None = None) -> np.ndarray:
    """``bool [n]``: the hits on a class boundary, those with a neighbouring beam that hit
    another class (planar scans: the next beam either side in bearing order, round a full
    circle; 3-D scans: the :data:`NEIGHBOURS_3D` nearest beam directions). ``cache``: a dict
    that keeps the neighbours of each beam pattern between calls."""
    if scan.labels is None:
        raise InputError("scan: has no labels (Scan.labels is None)")
    if cache is not None:
        key = (scan.bearings.shape, scan.bearings.tobytes())
        if key not in cache:
            cache[key] = _neighbours(scan.bearings)
        nb = cache[key]
    else:
        nb = _neighbours(scan.bearings)
    hit = scan.hit_mask()
    lab = np.where(hit, scan.labels, -1)
    other = lab[np.where(nb >= 0, nb, 0)]
    differs = (nb >= 0) & (other >= 1) & (other != lab[:, None])
    return hit & (lab >= 1) & differs.any(axis=1)


def _check_rates(base: float, range_slope: float, boundary: float, max_swap: float) -> None:
    for name, v in (("base", base), ("range_slope", range_slope), ("boundary", boundary)):
        if not (np.isfinite(v) and v >= 0):
            raise InputError(f"{name}: must be finite and >= 0, got {v}")
    if not 0 <= max_swap <= 1:
        raise InputError(f"max_swap: must lie in [0, 1], got {max_swap}")


def swap_probabilities(
    scans: Sequence[Scan],
    *,
    base: float = 0.1,
    range_slope: float = 0.1,
    boundary: float = 0.15,
    max_swap: float = 0.45,
) -> list[np.ndarray]:
    """Each scan's per-beam chance ``[n]`` that :func:`noisy_labels` swaps its label (module
    docstring), 0 for beams that hit nothing."""
    _check_rates(base, range_slope, boundary, max_swap)
    cache: dict = {}
    out = []
    for scan in scans:
        hit = scan.hit_mask()
        with np.errstate(invalid="ignore"):
            frac = np.clip(np.where(hit, scan.ranges, 0.0) / scan.sensor.max_range, 0.0, 1.0)
        p = base + range_slope * frac + boundary * boundary_beams(scan, cache=cache)
        out.append(np.where(hit, np.clip(p, 0.0, max_swap), 0.0))
    return out


def _tables(
    classes: Mapping[int, str] | str,
    confusion: Mapping[int, Mapping[int, float] | Sequence[int]] | None,
) -> tuple[list[int], dict[int, tuple[np.ndarray, np.ndarray]]]:
    """Sorted class ids and each class's neighbourhood ``(ids, cumulative weights)``."""
    if isinstance(classes, str):
        if classes not in FAMILIES:
            raise InputError(f"classes: {classes!r} is not one of {sorted(FAMILIES)}")
        classes, family_confusion = FAMILIES[classes]
        confusion = family_confusion if confusion is None else confusion
    ids = sorted(int(k) for k in classes)
    if not ids or ids[0] < 1:
        raise InputError(f"classes: expected a table of class ids >= 1, got {dict(classes)}")
    if confusion is None:
        for table, family_confusion in FAMILIES.values():
            if dict(classes) == table:
                confusion = family_confusion
                break
        else:  # every other class equally
            confusion = {c: [o for o in ids if o != c] for c in ids}
    hoods: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for c in ids:
        entry = confusion.get(c, {})
        if not isinstance(entry, Mapping):
            entry = dict.fromkeys(entry, 1.0)
        pairs = [(int(o), float(w)) for o, w in entry.items() if int(o) != c and w > 0]
        for o, w in pairs:
            if o not in ids or not np.isfinite(w):
                raise InputError(f"confusion[{c}]: class {o} (weight {w}) is not in classes")
        if pairs:
            hoods[c] = (np.array([o for o, _ in pairs]), np.cumsum([w for _, w in pairs]))
    return ids, hoods


def _probability_rows(
    noisy: np.ndarray,
    p: np.ndarray,
    hit: np.ndarray,
    ids: list[int],
    hoods: dict[int, tuple[np.ndarray, np.ndarray]],
    floor: float,
) -> np.ndarray:
    k = len(ids)
    col = {c: j for j, c in enumerate(ids)}
    # into[l]: how the probability a label l is wrong spreads over the other classes
    into = np.zeros((k, k))
    for c, (others, cum) in hoods.items():
        w = np.diff(np.concatenate([[0.0], cum])) / cum[-1]
        for o, wo in zip(others, w, strict=True):
            into[col[int(o)], col[c]] += wo
    for j, c in enumerate(ids):
        if into[j].sum() == 0 and c in hoods:  # nothing is mistaken for c: its own neighbours
            others, cum = hoods[c]
            into[j, [col[int(o)] for o in others]] = np.diff(np.concatenate([[0.0], cum]))
        into[j] = into[j] / into[j].sum() if into[j].sum() > 0 else 0.0
    rows = np.full((noisy.size, k), 1.0 / k)
    h = np.flatnonzero(hit)
    if h.size:
        j = np.array([col[int(c)] for c in noisy[h]], dtype=np.intp)
        spread = into[j]
        lone = spread.sum(axis=1) == 0  # a class nothing is confused with, nor it with any
        r = p[h, None] * spread
        r[np.arange(h.size), j] = 1.0 - np.where(lone, 0.0, p[h])
        rows[h] = (1.0 - floor) * r + floor / k
    return rows / rows.sum(axis=1, keepdims=True)


def noisy_labels(
    scans: Sequence[Scan],
    classes: Mapping[int, str] | str,
    rng: np.random.Generator | int | None = 0,
    *,
    base: float = 0.1,
    range_slope: float = 0.1,
    boundary: float = 0.15,
    confusion: Mapping[int, Mapping[int, float] | Sequence[int]] | None = None,
    max_swap: float = 0.45,
    probabilities: bool = False,
    floor: float = 0.01,
) -> list[Scan]:
    """New scans whose ``labels`` are what a segmentation network would give (module docstring).

    Parameters
    ----------
    scans : scans with true ``labels`` (the simulators'); ranges, poses and everything else are
        kept as they are.
    classes : the class table (id -> name; e.g. :data:`gpom.sim.streets.STREET_CLASSES`) or the
        name of a family of :data:`FAMILIES`. Every hit's label must be one of its ids.
    rng : a Generator or a seed (``None``: fresh entropy, not reproducible).
    base : the swap probability at range 0.
    range_slope : the swap probability added at the sensor's ``max_range`` (linear in range).
    boundary : the swap probability added on a class boundary (:func:`boundary_beams`).
    confusion : each class's confusable classes, ``{id: {other: weight}}`` or ``{id: [others]}``
        (equal weights); None: the family's table when ``classes`` is one of :data:`FAMILIES`,
        else every other class equally.
    max_swap : the largest swap probability; below 0.5 with ``probabilities``.
    probabilities : also give ``label_probabilities [n, K]`` (columns: ``sorted(classes)``).
    floor : the share of each row spread evenly over all classes (``probabilities`` only).

    Returns
    -------
    scans : new :class:`~gpom.core.scan.Scan` objects, one per scan; beams without a hit keep
        their label.
    """
    if probabilities and not max_swap < 0.5:
        raise InputError(
            f"max_swap: must be < 0.5 for the noisy label to top its row, got {max_swap}"
        )
    if not 0 <= floor < 1:
        raise InputError(f"floor: must lie in [0, 1), got {floor}")
    ids, hoods = _tables(classes, confusion)
    scans = list(scans)
    for i, scan in enumerate(scans):
        if not isinstance(scan, Scan) or scan.labels is None:
            raise InputError(f"scans[{i}]: expected a Scan with labels")
        true = scan.labels[scan.hit_mask()]
        unknown = np.setdiff1d(true, ids)
        if unknown.size:
            raise InputError(f"scans[{i}]: hits of classes {unknown.tolist()} not in {ids}")
    chances = swap_probabilities(
        scans, base=base, range_slope=range_slope, boundary=boundary, max_swap=max_swap
    )
    gen = _as_rng(rng)
    out = []
    for scan, p in zip(scans, chances, strict=True):
        n = scan.n_beams
        u, v = gen.random(n), gen.random(n)
        hit = scan.hit_mask()
        noisy = scan.labels.copy()
        for c, (others, cum) in hoods.items():
            swap = np.flatnonzero(hit & (scan.labels == c) & (u < p))
            if swap.size:
                pick = np.searchsorted(cum, v[swap] * cum[-1], side="right")
                noisy[swap] = others[np.minimum(pick, others.size - 1)]
        probs = _probability_rows(noisy, p, hit, ids, hoods, floor) if probabilities else None
        out.append(replace(scan, labels=noisy, label_probabilities=probs))
    return out
