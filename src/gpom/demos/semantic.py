"""The semantic demo (``gpom demo semantic``): simulated worlds with class truth mapped from the
labels a segmentation network would give, by the semantic GP
(:class:`~gpom.core.semantic.SemanticGPMap`), S-BKI at its best support and S-CSM
(:mod:`gpom.baselines.semantic`), each scored against the truth; the noisy labels themselves
scored where they are, at the held-out scans' hits.

Scenes (:data:`SEMANTIC_SCENES`; the spacing and beams in :data:`SCENE_SETTINGS`): a floor plan
(:func:`gpom.sim.floorplans.floor_plan`, a tour along its corridor and into every room off it, a
360-degree laser of 180 beams and 8 m), the street (:func:`gpom.sim.streets.street`, the
vehicle's ring, 181 beams over 180 degrees, 30 m) and the 3-D rooms (:func:`gpom.sim.rooms3d.
rooms`, the 16-ring LiDAR along the path). Every scan is told a pose drawn about its true one
with its covariance (3 cm, 0.01 rad), so every map's inputs are uncertain. Labels: the
simulators' true classes through :func:`gpom.sim.labels.noisy_labels` (``probabilities=True``:
10 % swapped at the sensor, 20 % at its range, 15 points more on class borders). Every
:data:`HOLD_OUT`-th scan is held out of every map.

Scored (:func:`gpom.evaluation.semantic.semantic_scores`: mIoU, accuracy, NLL of the true
category, top-label ECE), by :class:`SemanticTest`:

* ``all``: every cell (voxel) of the world's extent, its true category (free or its class)
  against each map's ``[P(free), P(k)]``; space no ray reached counts, as in the other demos;
* ``seen``: the cells the fitted scans reached, the occupied truth cells within one cell of a
  training hit and the free truth cells a training beam crossed;
* ``surface``: those occupied cells alone, their class against ``P(k | occupied)`` (each map's
  class columns renormalised): the semantics alone;
* ``held-out hits``: the held-out scans' hits at their told end points, their true class against
  ``P(k | occupied)``; the ``network`` row scores the noisy labels there (its NLL and ECE from
  its probabilities).

``metrics.json``, ``table.md`` and, with figures, ``semantic_<scene>.png`` (the truth beside each
map's most probable category; 3-D: the slice at 1 m) in ``out``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from gpom.baselines.semantic import SemanticBKIBaseline, SemanticCSMBaseline
from gpom.core.geometry import beam_points
from gpom.core.grid import grid_points
from gpom.core.scan import Scan, SensorModel
from gpom.demos.common import ProgressFactory, write_json
from gpom.errors import InputError
from gpom.evaluation.semantic import semantic_scores
from gpom.evaluation.semantic_scoring import BKI_SUPPORTS
from gpom.sim import rooms3d
from gpom.sim.floorplans import FLOORPLAN_CLASSES, floor_plan
from gpom.sim.labels import noisy_labels
from gpom.sim.laser import poses_along, simulate_scans
from gpom.sim.streets import STREET_CLASSES, street

__all__ = [
    "HOLD_OUT",
    "SCENE_SETTINGS",
    "SEMANTIC_SCENES",
    "SemanticScene",
    "SemanticTest",
    "baseline_rows",
    "floorplan_scene",
    "rooms_scene",
    "run_semantic",
    "scene_hits",
    "scene_test",
    "street_scene",
]

#: Every this-th scan of a scene is held out of every map.
HOLD_OUT = 4

#: The scored sets, as ``metrics.json`` names them (see the module notes).
SCORED_SETS = ("all", "seen", "surface", "held-out hits")

#: How each scene is scanned: ``spacing`` between scans along the path [m], ``beams`` a scan
#: (planar scenes; the 3-D rooms take every ``beam_step``-th beam of the 16-ring LiDAR) and the
#: scoring ``resolution`` [m] (cells; voxels in 3-D).
SCENE_SETTINGS: dict[str, dict] = {
    "floorplan": {"spacing": 0.5, "beams": 180, "resolution": 0.1},
    "street": {"spacing": 2.0, "beams": 181, "resolution": 0.2},
    "rooms": {"spacing": 1.5, "beam_step": 1, "resolution": 0.2},
}

#: The told poses' covariance of the planar scenes (3 cm, 0.01 rad); the 3-D rooms' the same in
#: x, y and yaw.
POSE_COV_2D = np.diag([0.03**2, 0.03**2, 0.01**2])


@dataclass
class SemanticScene:
    """A simulated scene with class truth: its scans with the true labels (``true``) and with
    the network's (``noisy``: labels and probabilities), both at the told poses; the true poses;
    ``label_at(points) -> class id`` (0 free); the world's ``bounds``, the scoring
    ``resolution``, the class ids, the label family and the classes' names."""

    name: str
    true: list[Scan]
    noisy: list[Scan]
    true_poses: np.ndarray
    label_at: Callable[[np.ndarray], np.ndarray]
    bounds: tuple
    resolution: float
    classes: list[int]
    family: str
    names: list[str]


# -- scenes -----------------------------------------------------------------------------------
def _tour(world, clearance: float = 0.45) -> np.ndarray:
    """Waypoints along the floor plan's corridor, into every room off it and back."""
    dist = ndimage.distance_transform_edt(~world.occupied) * world.resolution
    ys, xs = np.nonzero(dist >= clearance)
    cx = world.origin[0] + (xs + 0.5) * world.resolution
    cy_ = world.origin[1] + (ys + 0.5) * world.resolution

    def near(target):
        k = np.argmin((cx - target[0]) ** 2 + (cy_ - target[1]) ** 2)
        return (cx[k], cy_[k])

    corr = world.regions["corridor"]
    cy = 0.5 * (corr[1] + corr[3])
    doors = sorted(
        (d for d in world.features["doors"] if d[1] >= corr[1] - 0.3 and d[3] <= corr[3] + 0.3),
        key=lambda d: d[0],
    )
    pts = [(corr[0] + 0.8, cy)]
    for d in doors:
        dx, up = 0.5 * (d[0] + d[2]), d[1] > cy
        inside = (dx, d[3] + 0.8) if up else (dx, d[1] - 0.8)
        rooms = [r for r in world.features["rooms"] if r[0] <= dx <= r[2] and (r[1] > cy) == up]
        pts += [(dx, cy), inside]
        if rooms:
            r = rooms[0]
            pts += [near((0.5 * (r[0] + r[2]), 0.5 * (r[1] + r[3]))), inside]
        pts.append((dx, cy))
    pts.append((corr[2] - 0.8, cy))
    return np.array(pts)


def _planar(world, poses, sensor, n_beams, fov, family, classes, name, seed, resolution):
    scans = simulate_scans(world, poses, sensor, n_beams, fov, POSE_COV_2D, rng=seed)
    noisy = noisy_labels(scans, family, seed, probabilities=True)
    names = [world.classes[c] for c in classes]
    return SemanticScene(
        name, scans, noisy, poses, world.label_at, world.extent, resolution, classes, family, names
    )


def floorplan_scene(seed: int = 0) -> SemanticScene:
    """The floor plan :func:`~gpom.sim.floorplans.floor_plan` (walls, door frames, furniture,
    pillars), toured by a 360-degree laser (:data:`SCENE_SETTINGS`)."""
    settings = SCENE_SETTINGS["floorplan"]
    world = floor_plan(seed)
    poses = poses_along(_tour(world), settings["spacing"])
    dist = ndimage.distance_transform_edt(~world.occupied) * world.resolution
    iy, ix = (np.floor((poses[:, [1, 0]] - world.origin[::-1]) / world.resolution)).astype(int).T
    poses = poses[dist[iy, ix] >= 0.3]  # none in clutter
    sensor = SensorModel(range_std=0.02, max_range=8.0)
    classes = sorted(FLOORPLAN_CLASSES)
    return _planar(
        world,
        poses,
        sensor,
        settings["beams"],
        2 * np.pi,
        "floorplan",
        classes,
        "floor plan",
        seed,
        settings["resolution"],
    )


def street_scene(seed: int = 0) -> SemanticScene:
    """The street :func:`~gpom.sim.streets.street` (buildings, parked vehicles), the vehicle's
    ring scanned over 180 degrees (:data:`SCENE_SETTINGS`)."""
    settings = SCENE_SETTINGS["street"]
    world = street(seed)
    poses = poses_along(world.paths["vehicle"], settings["spacing"])
    sensor = SensorModel(range_std=0.02, max_range=30.0)
    classes = sorted(STREET_CLASSES)
    return _planar(
        world,
        poses,
        sensor,
        settings["beams"],
        np.pi,
        "street",
        classes,
        "street",
        seed,
        settings["resolution"],
    )


def rooms_scene(seed: int = 0, spacing: float | None = None) -> SemanticScene:
    """The 3-D rooms :func:`~gpom.sim.rooms3d.rooms` (floor, walls, ceiling, boxes, a pillar, a
    table, a ramp) scanned by the 16-ring LiDAR along the path (:data:`SCENE_SETTINGS`)."""
    settings = SCENE_SETTINGS["rooms"]
    world = rooms3d.rooms(seed)
    poses = rooms3d.path_poses(world, settings["spacing"] if spacing is None else spacing)
    rng = np.random.default_rng(seed)
    cov = np.zeros((6, 6))
    cov[0, 0] = cov[1, 1] = 0.03**2
    cov[5, 5] = 0.01**2
    told = poses.copy()
    told[:, [0, 1, 5]] += rng.normal(size=(len(poses), 3)) * [0.03, 0.03, 0.01]
    covs = np.broadcast_to(cov, (len(poses), 6, 6))
    full = rooms3d.LIDAR16
    pattern = rooms3d.BeamPattern(full.angles[:: settings["beam_step"]], full.sensor, full.name)
    scans = rooms3d.simulate(world, poses, pattern, told, covs, rng=rng)
    noisy = noisy_labels(scans, "rooms", seed, probabilities=True)
    classes = sorted(rooms3d.ROOMS_CLASSES)
    names = [rooms3d.ROOMS_CLASSES[c] for c in classes]
    return SemanticScene(
        "3-D rooms",
        scans,
        noisy,
        poses,
        world.label_at,
        world.extent,
        settings["resolution"],
        classes,
        "rooms",
        names,
    )


#: The demo's scenes: key -> ``maker(seed)``.
SEMANTIC_SCENES: dict[str, Callable[[int], SemanticScene]] = {
    "floorplan": floorplan_scene,
    "street": street_scene,
    "rooms": rooms_scene,
}


# -- what each map is scored on ---------------------------------------------------------------
def scene_hits(scans: Sequence[Scan], poses: np.ndarray | None = None):
    """End points ``[H, d]``, sensor origins ``[H, d]``, labels ``[H]`` and scan index ``[H]``
    of every hit of ``scans`` (``poses``: instead of the told ones)."""
    pts, org, lab, idx = [], [], [], []
    for i, s in enumerate(scans):
        pose = s.pose if poses is None else poses[i]
        hit = s.hit_mask()
        b = s.bearings[hit]
        pts.append(beam_points(pose, s.mount, s.ranges[hit], b))
        origin = beam_points(pose, s.mount, 0.0, np.zeros(b.shape[1:]))
        org.append(np.broadcast_to(origin, pts[-1].shape))
        lab.append(s.labels[hit])
        idx.append(np.full(hit.sum(), i))
    return np.vstack(pts), np.vstack(org), np.concatenate(lab), np.concatenate(idx)


def _flat_index(points, origin, resolution, shape):
    ijk = np.floor((points - origin) / resolution).astype(np.int64)  # x, y[, z]
    inside = np.all((ijk >= 0) & (ijk < np.array(shape[::-1])), axis=1)
    return np.ravel_multi_index(tuple(ijk[inside][:, ::-1].T), shape)


def _seen_cells(scene, train, poses, truth, shape, origin):
    """The occupied truth cells within one cell of a training hit (at its true end point) and
    the free truth cells a training beam crossed (flat masks)."""
    res = scene.resolution
    near = np.zeros(shape, dtype=bool)
    near.ravel()[_flat_index(scene_hits(train, poses)[0], origin, res, shape)] = True
    near = ndimage.binary_dilation(near, np.ones((3,) * len(shape), dtype=bool)).ravel()
    crossed = np.zeros(int(np.prod(shape)), dtype=bool)
    for s, pose in zip(train, poses, strict=True):
        valid = s.valid_mask()
        r = np.where(s.hit_mask(), s.ranges, s.sensor.max_range)[valid]
        b = s.bearings[valid]
        steps = np.arange(0.5 * res, r.max(), 0.5 * res)
        t = steps[None, :] * np.ones((len(r), 1))
        ok = t < (r[:, None] - res)
        bb = np.repeat(b[:, None] if b.ndim == 1 else b[:, None, :], len(steps), axis=1)
        crossed[_flat_index(beam_points(pose, s.mount, t[ok], bb[ok]), origin, res, shape)] = True
    return near & (truth > 0), crossed & (truth == 0)


def _scores(y: np.ndarray, proba: np.ndarray) -> dict:
    s = semantic_scores(y, np.clip(np.nan_to_num(proba, nan=0.0), 0.0, 1.0))
    return {k: float(s[k]) for k in ("miou", "accuracy", "nll", "ece")} | {
        "iou": [None if not np.isfinite(v) else float(v) for v in s["iou"]]
    }


def _given_occupied(proba: np.ndarray) -> np.ndarray:
    cls = proba[:, 1:]
    return cls / np.maximum(cls.sum(axis=1, keepdims=True), 1e-300)


@dataclass
class SemanticTest:
    """What every map of a scene is scored on (the module notes): the fit scans (``train``,
    noisy labels, told poses); the scored cells' centres ``cells [M, d]`` and true categories
    ``y [M]`` (0 free, ``k`` the scene's ``classes[k - 1]``), with the masks ``seen`` and
    ``surface`` over them; with ``every_cell`` the cells are the whole grid (``shape``, row-major
    as :func:`~gpom.core.grid.grid_points`), else only the seen ones; the held-out hits
    ``hits [H, d]``, their true classes ``hits_y [H]`` (0-based) and the network's probabilities
    there ``network [H, K]``."""

    train: list[Scan]
    cells: np.ndarray
    y: np.ndarray
    seen: np.ndarray
    surface: np.ndarray
    every_cell: bool
    shape: tuple[int, ...]
    hits: np.ndarray
    hits_y: np.ndarray
    network: np.ndarray

    def score(self, proba_cells: np.ndarray, proba_hits: np.ndarray) -> dict[str, dict]:
        """A map's scores: ``proba_cells [M, K + 1]`` at :attr:`cells` (``[P(free), P(k)]``),
        ``proba_hits [H, K + 1]`` at :attr:`hits`. ``{set: {miou, accuracy, nll, ece, iou}}``
        for each of :data:`SCORED_SETS` (``all`` only with ``every_cell``); ``seen`` also
        ``occ_nll``, the log loss of occupied against free there."""
        out = {}
        if self.every_cell:
            out["all"] = _scores(self.y, proba_cells)
        seen = proba_cells[self.seen]
        out["seen"] = _scores(self.y[self.seen], seen)
        p = np.clip(1.0 - seen[:, 0], 1e-12, 1 - 1e-12)
        occupied = self.y[self.seen] > 0
        out["seen"]["occ_nll"] = float(-np.mean(np.where(occupied, np.log(p), np.log1p(-p))))
        surface = _given_occupied(proba_cells[self.surface])
        out["surface"] = _scores(self.y[self.surface] - 1, surface)
        out["held-out hits"] = _scores(self.hits_y, _given_occupied(proba_hits))
        return out

    def score_network(self) -> dict[str, dict]:
        """The noisy labels' scores at the held-out hits (their probabilities)."""
        return {"held-out hits": _scores(self.hits_y, self.network)}


def scene_test(
    scene: SemanticScene, every_cell: bool = True, hold_out: int = HOLD_OUT
) -> SemanticTest:
    """Split ``scene`` (every ``hold_out``-th scan held out) and lay out what its maps are
    scored on (:class:`SemanticTest`)."""
    n = len(scene.true)
    held = np.arange(n) % hold_out == hold_out - 1
    if held.all() or not held.any():
        raise InputError(f"semantic scene {scene.name}: {n} scans leave nothing to fit or score")
    train = [s for s, h in zip(scene.noisy, held, strict=True) if not h]
    test_true = [s for s, h in zip(scene.true, held, strict=True) if h]
    test_noisy = [s for s, h in zip(scene.noisy, held, strict=True) if h]
    cells, shape, origin = grid_points(scene.bounds, scene.resolution)
    truth = scene.label_at(cells)
    code = np.zeros(int(max(scene.classes)) + 1, dtype=np.int64)
    code[np.asarray(scene.classes)] = np.arange(1, len(scene.classes) + 1)
    y = code[np.asarray(truth, dtype=np.int64)]
    surface, free = _seen_cells(scene, train, scene.true_poses[~held], truth, shape, origin)
    seen = surface | free
    if not every_cell:
        cells, y, surface, seen = cells[seen], y[seen], surface[seen], np.ones(seen.sum(), bool)
    hits, _, labels, _ = scene_hits(test_true)
    network = np.vstack([s.label_probabilities[s.hit_mask()] for s in test_noisy])
    return SemanticTest(
        train, cells, y, seen, surface, every_cell, shape, hits, code[labels] - 1, network
    )


def baseline_rows(scene: SemanticScene, test: SemanticTest) -> list[tuple]:
    """S-BKI at each of :data:`~gpom.evaluation.semantic_scoring.BKI_SUPPORTS` and S-CSM (free
    points every cell), on the scene's resolution, fitted on the fit scans' labelled hits and
    sensor origins: ``(name, scores, seconds, probabilities at the cells)`` rows (names
    ``S-BKI ell 0.3``, ..., ``S-CSM``)."""
    pts, org, lab, _ = scene_hits(test.train)
    rows = []
    for ell in BKI_SUPPORTS:
        t = time.perf_counter()
        bki = SemanticBKIBaseline(resolution=scene.resolution, ell=ell, classes=scene.classes)
        bki.fit(pts, lab, org)
        cells = bki.predict_proba(test.cells)
        scores = test.score(cells, bki.predict_proba(test.hits))
        rows.append((f"S-BKI ell {ell:g}", scores, time.perf_counter() - t, cells))
    t = time.perf_counter()
    csm = SemanticCSMBaseline(
        resolution=scene.resolution, free_resolution=scene.resolution, classes=scene.classes
    )
    csm.fit(pts, lab, org)
    cells = csm.predict_proba(test.cells)
    scores = test.score(cells, csm.predict_proba(test.hits))
    rows.append(("S-CSM", scores, time.perf_counter() - t, cells))
    return rows


def best_bki(rows: list[tuple]) -> tuple[dict, dict]:
    """S-BKI at its best among :func:`baseline_rows`' ``rows``: for each scored set, the scores
    of the support with the highest mIoU there, and which support that is (``{set: ell}``)."""
    bki = [(float(r[0].split()[-1]), r[1]) for r in rows if r[0].startswith("S-BKI")]
    best, ell = {}, {}
    for key in bki[0][1]:
        e, s = max(bki, key=lambda r: r[1][key]["miou"])
        best[key], ell[key] = s[key], e
    return best, ell


# -- the demo ---------------------------------------------------------------------------------
def _gp(scene: SemanticScene, test: SemanticTest, mapper_params: dict):
    """The occupancy map and the semantic GP on the fit scans (one-hot labels); their
    probabilities at the cells and the held-out hits; seconds."""
    from gpom.core.mapper import GPOccupancyMap
    from gpom.core.semantic import SemanticGPMap

    t = time.perf_counter()
    occ = GPOccupancyMap(**mapper_params).fit(test.train)
    if test.every_cell:
        p_cells = occ.grid(scene.bounds, scene.resolution).probability.ravel()
    else:
        p_cells = occ.predict_proba(test.cells)
    p_hits = occ.predict_proba(test.hits)
    model = SemanticGPMap(occ, classes=scene.classes, use_probabilities=False).fit(test.train)
    proba = [
        np.column_stack([1.0 - p, p[:, None] * model.predict_class_proba(x)])
        for p, x in ((p_cells, test.cells), (p_hits, test.hits))
    ]
    return model, proba, time.perf_counter() - t


def _categories(proba: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    return np.argmax(proba, axis=1).reshape(shape)


def _figure(path: Path, scene: SemanticScene, test: SemanticTest, maps: dict) -> Path:
    """The truth beside each map's most probable category (3-D: the layer holding 1 m)."""
    from gpom.io.semantic import FREE_RGB, class_colors
    from gpom.plotting import pyplot, save_figure

    plt = pyplot()
    _, colors = class_colors(np.asarray(scene.classes), None)
    lut = np.vstack([FREE_RGB, colors]).astype(np.uint8)
    shape, res = test.shape, scene.resolution
    dim = len(shape)
    lo = np.asarray(scene.bounds[:dim], dtype=float)
    layer = None
    if dim == 3:
        layer = int(np.clip(np.floor((1.0 - lo[2]) / res), 0, shape[0] - 1))
    extent = (lo[0], lo[0] + shape[-1] * res, lo[1], lo[1] + shape[-2] * res)
    panels = {"truth": test.y.reshape(shape), **maps}
    ny, nx = shape[-2:]
    w = 5.0
    h = float(np.clip(w * ny / max(nx, 1), 1.8, 6.0))
    fig, axes = plt.subplots(len(panels), 1, figsize=(w + 2.2, len(panels) * (h + 0.4) + 0.4))
    for ax, (title, image) in zip(np.atleast_1d(axes), panels.items(), strict=True):
        image = image if layer is None else image[layer]
        ax.imshow(lut[image], origin="lower", extent=extent, interpolation="nearest")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=np.array(FREE_RGB) / 255, edgecolor="0.5", label="free")]
    handles += [
        Patch(facecolor=c / 255, label=name) for name, c in zip(scene.names, colors, strict=True)
    ]
    np.atleast_1d(axes)[0].legend(
        handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8
    )
    where = "" if layer is None else f", z = {lo[2] + (layer + 0.5) * res:.2f} m"
    fig.suptitle(f"{scene.name}: most probable category, {res:g} m cells{where}", fontsize=10)
    save_figure(fig, path)
    plt.close(fig)
    return path


def _table(results: dict) -> str:
    """``table.md``: per scene, each map's mIoU, NLL and ECE on each scored set, and seconds."""
    lines = []
    for r in results.values():
        sets = [s for s in SCORED_SETS if s in r["rows"]["GP"]]
        lines += [
            "",
            f"{r['name']} ({', '.join(r['names'])}): {r['scans']} scans, every {HOLD_OUT}th "
            f"held out, {r['resolution']:g} m cells",
            "",
            "| map | " + " | ".join(f"{s} mIoU | NLL | ECE" for s in sets) + " | s |",
            "|---|" + "---|---|---|" * len(sets) + "---|",
        ]
        for name, row in r["rows"].items():
            cells = []
            for s in sets:
                v = row.get(s)
                cells += (
                    ["", "", ""]
                    if v is None
                    else [f"{v['miou']:.3f}", f"{v['nll']:.3f}", f"{v['ece']:.3f}"]
                )
            seconds = r["seconds"].get(name)
            label = name
            if name == "S-BKI (best)":
                label += " (ell " + ", ".join(f"{r['bki_ell'][s]:g}" for s in sets) + " m)"
            shown = "" if seconds is None else f"{seconds:.1f}"
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {shown} |")
    return "\n".join(lines).lstrip("\n") + "\n"


def run_semantic(
    out: Path,
    seed: int = 0,
    resolution: float | None = None,
    progress: ProgressFactory | None = None,
    figures: bool = True,
    scenes: Sequence[str] = tuple(SEMANTIC_SCENES),
    mapper_params: dict | None = None,
) -> dict:
    """Map each of ``scenes`` (keys of :data:`SEMANTIC_SCENES`) by the semantic GP, S-BKI and
    S-CSM and score them against the truth (the module notes); write ``metrics.json``,
    ``table.md`` and the figures into ``out``. ``resolution``: every scene's cells (None: each
    scene's own, :data:`SCENE_SETTINGS`); ``mapper_params`` go to
    :class:`~gpom.core.mapper.GPOccupancyMap`."""
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    unknown = [s for s in scenes if s not in SEMANTIC_SCENES]
    if unknown:
        raise InputError(f"semantic scenes: unknown {unknown}; choose of {list(SEMANTIC_SCENES)}")
    params = {"random_state": seed, **(mapper_params or {})}
    results: dict = {}
    for key in scenes:
        scene = SEMANTIC_SCENES[key](seed)
        if resolution is not None:
            scene.resolution = float(resolution)
        test = scene_test(scene, every_cell=True)
        model, (gp_cells, gp_hits), gp_seconds = _gp(scene, test, params)
        rows = {"network (noisy labels)": test.score_network(), "GP": test.score(gp_cells, gp_hits)}
        seconds = {"GP": round(gp_seconds, 1)}
        baselines = baseline_rows(scene, test)
        best, ell = best_bki(baselines)
        rows["S-BKI (best)"] = best
        for name, scores, took, _ in baselines:
            if name == "S-CSM":
                rows[name] = scores
            seconds[name] = round(took, 2)
        seconds["S-BKI (best)"] = round(sum(r[2] for r in baselines if r[0] != "S-CSM"), 2)
        results[key] = {
            "name": scene.name,
            "names": scene.names,
            "classes": [int(c) for c in scene.classes],
            "scans": len(scene.true),
            "resolution": scene.resolution,
            "cells": int(test.y.size),
            "seen_cells": int(test.seen.sum()),
            "surface_cells": int(test.surface.sum()),
            "held_out_hits": len(test.hits),
            "rows": rows,
            "bki_ell": ell,
            "s_bki": {r[0]: r[1] for r in baselines if r[0] != "S-CSM"},
            "seconds": seconds,
            "gp_model": {
                "beta": float(model.beta_),
                "gamma": float(model.gamma_),
                "calibration": str(model.calibration_),
            },
        }
        if figures:
            cells = {r[0]: r[3] for r in baselines}
            best_ell = ell["seen"]
            maps = {
                "semantic GP": _categories(gp_cells, test.shape),
                f"S-BKI, ell {best_ell:g} m": _categories(
                    cells[f"S-BKI ell {best_ell:g}"], test.shape
                ),
                "S-CSM": _categories(cells["S-CSM"], test.shape),
            }
            _figure(out / f"semantic_{key}.png", scene, test, maps)
        bar = None if progress is None else progress(scene.name)
        if bar is not None:
            bar(1, 1)
    table = _table(results)
    metrics = {
        "scene": "semantic",
        "seed": seed,
        "hold_out": HOLD_OUT,
        "scenes": results,
        "seconds": round(time.perf_counter() - start, 1),
    }
    write_json(out / "metrics.json", metrics)
    (out / "table.md").write_text(table)
    metrics["_table"] = table
    return metrics
