"""Held-out scans and their labelled test points: what calibrates the PLSC on scans a map has
not seen (:mod:`gpom.core.calibration`) and what scores a map of a real log
(:func:`gpom.evaluation.score_held_out`).

A held-out scan's hits are *occupied* test points, points along its beams short of the hits
*free*; their inputs are exact (the pose mean and the measured range): test points are labels,
not uncertain inputs. The protocols (:func:`hold_out`) are in ``docs/calibration.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from gpom.core.geometry import beam_points
from gpom.core.scan import Scan
from gpom.core.training import training_points
from gpom.errors import InputError

__all__ = [
    "HELD_OUT_FREE_OFFSET",
    "HELD_OUT_FREE_SPACING",
    "HOLD_OUT_BLOCK",
    "HOLD_OUT_GAP",
    "HOLD_OUT_PROTOCOLS",
    "HOLD_OUT_RAYS",
    "HeldOutPoints",
    "held_out_points",
    "hold_out",
    "split_beams",
    "split_held_out",
    "uniform_held_out_points",
]

HELD_OUT_FREE_OFFSET = 0.25
"""Free test samples along a held-out beam (:func:`held_out_points`): the first this far short
of the hit [m] ..."""
HELD_OUT_FREE_SPACING = 0.5
"""... then every this far back towards the sensor [m]."""


@dataclass(frozen=True)
class HeldOutPoints:
    """Labelled test points of held-out scans: ``points [N, 2]`` (world frame), ``occupied
    [N]`` (True at a hit, False at a free sample) and ``scan [N]``, the index of the held-out
    scan (in the list given to :func:`held_out_points`) each point comes from."""

    points: np.ndarray
    occupied: np.ndarray
    scan: np.ndarray

    def __len__(self) -> int:
        return int(self.occupied.size)


HOLD_OUT_PROTOCOLS = ("blocks", "every", "scans", "rays", "points")
"""How ``hold_out`` picks its scans and test points (:func:`hold_out`): ``blocks``, the
literature's (Hilbert maps, Bayesian Hilbert maps: blocks of consecutive scans held out, free
points uniform along each beam up to just short of its hit); ``every``, every N-th scan with free
points at fixed spacing from 0.25 m short of the hit (easier on walls); ``scans``, every N-th
scan with the literature's points (sparse 3-D keyframes); ``rays``, the same with at most
:data:`HOLD_OUT_RAYS` rays of each held-out scan, drawn at random (dense LiDAR and depth
scans); ``points``, every N-th beam of every scan held out (:func:`split_beams`), the rest
fitted, with the literature's points: a single scan, or a few, scored on the beams the map did
not see."""
HOLD_OUT_BLOCK = 40
"""Consecutive scans in a held-out block (protocol ``blocks``)."""
HOLD_OUT_GAP = 0.1
"""Free test points of protocol ``blocks`` stop this far short of the hit [m]."""
HOLD_OUT_RAYS = 2000
"""Rays of a held-out scan scored by protocol ``rays`` at most (drawn at random)."""


def split_held_out(scans: Sequence[Scan], every: int = 10, start: int = 0, block: int = 1):
    """Split ``scans`` into those to fit on and those held out.

    The scans are taken in blocks of ``block`` consecutive scans; every ``every``-th block,
    starting at block ``start`` (blocks ``start, start + every, ...``), is held out. With
    ``block = 1`` that is every ``every``-th scan.

    Returns
    -------
    (train, held_out) : two lists of scans, each in the original order.
    """
    every, start, block = int(every), int(start), int(block)
    if every < 2:
        raise InputError(f"every: must be >= 2 (1 would hold out every scan), got {every}")
    if not 0 <= start < every:
        raise InputError(f"start: must be in [0, every), got {start}")
    if block < 1:
        raise InputError(f"block: must be >= 1, got {block}")
    scans = list(scans)
    held = (np.arange(len(scans)) // block) % every == start
    return [s for s, h in zip(scans, held, strict=True) if not h], [
        s for s, h in zip(scans, held, strict=True) if h
    ]


def split_beams(scans: Sequence[Scan], every: int) -> tuple[list[Scan], list[Scan]]:
    """Split every scan of ``scans`` by its beams: the ``every``-th, ``2 every``-th, ... beam
    (beam indices ``every - 1, 2 every - 1, ...``, in the scan's own order) held out, the rest
    kept. Each part keeps its beams' ranges, bearings, labels and label probabilities, and the
    scan's pose, covariance, sensor and time.

    Returns
    -------
    (train, held_out) : the scans with the kept beams and the scans with the held-out beams,
        one of each for every scan (a part with no beam is left out).
    """
    every = int(every)
    if every < 2:
        raise InputError(f"every: must be >= 2 (1 would hold out every beam), got {every}")
    train, held = [], []
    for s in scans:
        out = np.arange(s.n_beams) % every == every - 1
        for part, keep in ((held, out), (train, ~out)):
            if keep.any():
                part.append(_beams(s, keep))
    return train, held


def _beams(scan: Scan, keep: np.ndarray) -> Scan:
    """``scan`` with only the beams ``keep`` (a mask)."""
    labels = None if scan.labels is None else scan.labels[keep]
    probabilities = scan.label_probabilities
    return replace(
        scan,
        ranges=scan.ranges[keep],
        bearings=scan.bearings[keep],
        labels=labels,
        label_probabilities=None if probabilities is None else probabilities[keep],
    )


def held_out_points(
    scans: Sequence[Scan],
    *,
    free_spacing: float = HELD_OUT_FREE_SPACING,
    free_offset: float = HELD_OUT_FREE_OFFSET,
) -> HeldOutPoints:
    """The test points of held-out ``scans``, at the scans' poses as given.

    The geometry is :func:`gpom.core.training.training_points`' (the sensor's mounting pose, its
    maximum range; invalid beams dropped), with exact inputs: each point is where the beam puts
    it for the pose mean and the measured range (pose covariance and sensor noise are ignored:
    test points are labels, not uncertain inputs). Each hit is *occupied*; free samples lie
    ``free_offset`` short of the hit, then every ``free_spacing`` back towards the sensor; a
    max-range beam gives free samples from its maximum range back. No near-hit samples: the
    first free sample stays more than a 0.2 m cell away from the hit along the beam, so a map
    is not asked to resolve what lies inside the wall's own cell.

    Which poses to use is the caller's choice and decides what is measured: score a map on
    held-out scans at the poses of the same kind it was built from (dead-reckoned scans for a
    dead-reckoned map, loop-closed scans for a loop-closed one).
    """
    scans = list(scans)
    if not scans:
        raise InputError("held-out scans: none given")
    exact = {}
    plain = []
    for s in scans:
        key = id(s.sensor)
        if key not in exact:
            exact[key] = replace(s.sensor, range_std=0.0, bearing_std=0.0)
        plain.append(replace(s, pose_cov=np.zeros_like(s.pose_cov), sensor=exact[key]))
    t = training_points(
        plain, free_spacing=free_spacing, free_offset=free_offset, near_hit_offsets=()
    )
    return HeldOutPoints(t.mean, t.y > 0, t.scan)


def uniform_held_out_points(
    scans: Sequence[Scan],
    *,
    gap: float = HOLD_OUT_GAP,
    seed: int = 0,
    max_rays: int | None = None,
) -> HeldOutPoints:
    """The test points of held-out ``scans`` as the literature draws them (Hilbert maps,
    Bayesian Hilbert maps): for every beam that hit something, the hit (*occupied*) and one free
    point drawn uniformly along the beam between the sensor and ``gap`` short of the hit (so a
    map's wall sharpness counts). No-return and invalid beams give no test points: nothing says
    where their free space ends. Exact inputs at the scans' poses, as :func:`held_out_points`.
    ``max_rays``: at most this many of each scan's rays that hit, drawn at random (None: all).
    """
    scans = list(scans)
    if not scans:
        raise InputError("held-out scans: none given")
    if max_rays is not None and int(max_rays) < 1:
        raise InputError(f"max_rays: must be >= 1 or None, got {max_rays}")
    rng = np.random.default_rng(seed)
    points, occupied, index = [], [], []
    for k, s in enumerate(scans):
        hit = s.hit_mask()
        if max_rays is not None and hit.sum() > max_rays:
            keep_rays = np.sort(rng.choice(np.flatnonzero(hit), int(max_rays), replace=False))
            hit = np.zeros_like(hit)
            hit[keep_rays] = True
        r, phi = s.ranges[hit], s.bearings[hit]
        t = rng.uniform(0.0, 1.0, r.size) * np.maximum(r - gap, 0.0)
        keep = t > 0
        mount = s.mount
        points += [beam_points(s.pose, mount, r, phi), beam_points(s.pose, mount, t, phi)[keep]]
        occupied += [np.ones(r.size, bool), np.zeros(int(keep.sum()), bool)]
        index.append(np.full(r.size + int(keep.sum()), k))
    return HeldOutPoints(
        np.concatenate(points).reshape(-1, scans[0].dim),
        np.concatenate(occupied),
        np.concatenate(index),
    )


def hold_out(
    scans: Sequence[Scan], every: int, protocol: str = "blocks"
) -> tuple[list[Scan], list[Scan], HeldOutPoints]:
    """Hold out a share ``1 / every`` of ``scans`` for scoring by ``protocol`` (one of
    :data:`HOLD_OUT_PROTOCOLS`): ``(scans to fit on, held-out scans, their test points)``.

    ``blocks``: every ``every``-th block of :data:`HOLD_OUT_BLOCK` consecutive scans (fewer in a
    log of under ``every`` such blocks: ``len(scans) // every``), from the middle block of the
    first ``every`` (so the first scans are fitted on), scored on
    :func:`uniform_held_out_points`. ``every``: every ``every``-th scan, scored on
    :func:`held_out_points`. ``scans``: every ``every``-th scan (the ``every``-th, the
    ``2 every``-th, ...), scored on :func:`uniform_held_out_points`: the protocol of sparse 3-D
    keyframes (la3dm's sequences: twelve scans, every fourth held out). ``rays``: as ``scans``,
    at most :data:`HOLD_OUT_RAYS` random rays of each held-out scan (dense LiDAR and depth
    sequences: tens of thousands of rays a scan). ``points``: every ``every``-th beam of every
    scan held out (:func:`split_beams`; the scans to fit on and the held-out scans are the
    kept and the held-out beams of each scan), scored on :func:`uniform_held_out_points`: one
    labelled LiDAR scan, or a few, with every fourth point held out.
    """
    if protocol not in HOLD_OUT_PROTOCOLS:
        raise InputError(
            f"hold_out_protocol: expected {' or '.join(HOLD_OUT_PROTOCOLS)}, got {protocol!r}"
        )
    if protocol == "every":
        train, held = split_held_out(scans, every)
        return train, held, held_out_points(held) if held else None
    if protocol == "points":
        train, held = split_beams(scans, every)
        return train, held, uniform_held_out_points(held) if held else None
    if protocol in ("scans", "rays"):
        train, held = split_held_out(scans, every, start=int(every) - 1)
        rays = HOLD_OUT_RAYS if protocol == "rays" else None
        return train, held, uniform_held_out_points(held, max_rays=rays) if held else None
    every = int(every)
    block = min(HOLD_OUT_BLOCK, max(1, len(scans) // every))
    train, held = split_held_out(scans, every, start=every // 2, block=block)
    return train, held, uniform_held_out_points(held) if held else None
