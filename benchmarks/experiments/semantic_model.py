"""The semantic GP map (``gpom.core.semantic.SemanticGPMap``) against S-BKI and S-CSM
(``gpom.baselines.semantic``) and the noisy labels themselves, on three simulated scenes.

Scenes: (a) a floor plan (``gpom.sim.floorplans.floor_plan(0)``, a tour along its corridor and
into every room off it, a scan every 0.5 m, a 360-degree laser of 180 beams and 8 m), (b) the
street (``gpom.sim.streets.street(0)``, the vehicle's ring, a scan every 2 m, 181 beams over 180
degrees, 30 m), (c) the 3-D rooms (``gpom.sim.rooms3d.rooms(0)``, a 16-ring LiDAR every
``--rooms-spacing`` m of the path). Every scan is told a pose drawn about its true one with
that covariance (2-D: 3 cm, 0.01 rad; 3-D: 3 cm, 0.01 rad of yaw), so the inputs are uncertain
and the maps carry it. Labels: the simulators' true classes through
``gpom.sim.labels.noisy_labels(..., family, seed, probabilities=True)`` (10 % swapped at the
sensor, 20 % at its range, 15 points more on class borders). Every 4th scan is held out.

Scored (``gpom.evaluation.semantic``): mIoU, accuracy, NLL of the true class, top-label ECE,

* ``surface``: the occupied truth cells (voxels) within one cell of a training hit, their true
  class against ``P(k | occupied)`` (each map's class columns renormalised): the semantics alone;
* ``full``: those and the free truth cells the training beams crossed, as class ``free``,
  against the full ``[P(free), P(k)]``: occupancy and semantics together;
* ``held-out hits``: the held-out scans' hits (at their told end points), their true class
  against ``P(k | occupied)``; the ``network`` row is the noisy labels there (its NLL and ECE
  from its probabilities).

Maps: the semantic GP as it comes (one-hot labels, the softmax link calibrated on held-out
scans through the labels' confusion), the same with the labels' noise left out of the
calibration, and with the network's probabilities as the label vectors; with ``--variants``
also ``gamma`` fixed at 1 and free in [0.01, 100] (``gpom.core.semantic.GAMMA_BOUNDS``), the
clip link, the softmax link uncalibrated at ``beta = 5`` and a class GP with its own
squared-exponential kernel; S-BKI at ``ell`` 0.3, 0.5, 1.0 m and S-CSM (free points every cell),
on the cells' resolution. The occupancy map is fitted once and shared by the GP's rows.

``python benchmarks/experiments/semantic_model.py`` (all three scenes, about 5 minutes on two
cores; ``--variants`` about 8); ``--scene floorplan`` for one. Results in ``docs/semantic.md``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from gpom.baselines.semantic import SemanticBKIBaseline, SemanticCSMBaseline
from gpom.core import semantic
from gpom.core.geometry import beam_points
from gpom.core.grid import grid_points
from gpom.core.mapper import GPOccupancyMap
from gpom.core.scan import Scan, SensorModel
from gpom.core.semantic import SemanticGPMap
from gpom.evaluation.semantic import semantic_scores
from gpom.kernels import SquaredExponentialKernel
from gpom.sim import rooms3d
from gpom.sim.floorplans import FLOORPLAN_CLASSES, floor_plan
from gpom.sim.labels import noisy_labels
from gpom.sim.laser import poses_along, simulate_scans
from gpom.sim.streets import STREET_CLASSES, street

HOLD_OUT = 4  # every 4th scan held out
BKI_SUPPORTS = (0.3, 0.5, 1.0)


@dataclass
class Scene:
    name: str
    true: list[Scan]  # true labels, told poses
    noisy: list[Scan]  # noisy labels (and probabilities), told poses
    true_poses: np.ndarray
    label_at: object  # points -> true class (0 free)
    bounds: tuple
    resolution: float
    classes: list[int]
    family: str
    names: list[str]


# -- scenes ---------------------------------------------------------------------------------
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


POSE_COV_2D = np.diag([0.03**2, 0.03**2, 0.01**2])


def _planar(world, poses, sensor, n_beams, fov, family, classes, name, seed, resolution):
    scans = simulate_scans(world, poses, sensor, n_beams, fov, POSE_COV_2D, rng=seed)
    noisy = noisy_labels(scans, family, seed, probabilities=True)
    names = [world.classes[c] for c in classes]
    return Scene(
        name, scans, noisy, poses, world.label_at, world.extent, resolution, classes, family, names
    )


def floorplan_scene(seed: int = 0) -> Scene:
    world = floor_plan(seed)
    poses = poses_along(_tour(world), 0.5)
    dist = ndimage.distance_transform_edt(~world.occupied) * world.resolution
    iy, ix = (np.floor((poses[:, [1, 0]] - world.origin[::-1]) / world.resolution)).astype(int).T
    poses = poses[dist[iy, ix] >= 0.3]  # none in clutter
    sensor = SensorModel(range_std=0.02, max_range=8.0)
    classes = sorted(FLOORPLAN_CLASSES)
    return _planar(
        world, poses, sensor, 180, 2 * np.pi, "floorplan", classes, "floor plan", seed, 0.1
    )


def street_scene(seed: int = 0) -> Scene:
    world = street(seed)
    poses = poses_along(world.paths["vehicle"], 2.0)
    sensor = SensorModel(range_std=0.02, max_range=30.0)
    classes = sorted(STREET_CLASSES)
    return _planar(world, poses, sensor, 181, np.pi, "street", classes, "street", seed, 0.2)


def rooms_scene(seed: int = 0, spacing: float = 1.0) -> Scene:
    world = rooms3d.rooms(seed)
    poses = rooms3d.path_poses(world, spacing)
    rng = np.random.default_rng(seed)
    cov = np.zeros((6, 6))
    cov[0, 0] = cov[1, 1] = 0.03**2
    cov[5, 5] = 0.01**2
    told = poses.copy()
    told[:, [0, 1, 5]] += rng.normal(size=(len(poses), 3)) * [0.03, 0.03, 0.01]
    covs = np.broadcast_to(cov, (len(poses), 6, 6))
    scans = rooms3d.simulate(world, poses, rooms3d.LIDAR16, told, covs, rng=rng)
    noisy = noisy_labels(scans, "rooms", seed, probabilities=True)
    classes = sorted(rooms3d.ROOMS_CLASSES)
    names = [rooms3d.ROOMS_CLASSES[c] for c in classes]
    return Scene(
        "3-D rooms", scans, noisy, poses, world.label_at, world.extent, 0.2, classes, "rooms", names
    )


# -- what each map sees, and the truth ------------------------------------------------------
def _hits(scans: list[Scan], poses: np.ndarray | None = None):
    """End points, sensor origins and scan index of every hit (``poses``: instead of the told
    ones)."""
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


def _cell_index(points, origin, resolution, shape):
    dim = points.shape[1]
    ijk = np.floor((points - origin) / resolution).astype(np.int64)  # x, y[, z]
    dims = shape[::-1]
    inside = np.all((ijk >= 0) & (ijk < np.array(dims)), axis=1)
    flat = np.ravel_multi_index(tuple(ijk[inside][:, ::-1].T), shape) if dim else None
    return flat, inside


def scored_cells(scene: Scene, train: list[Scan], poses: np.ndarray):
    """The scored cells' centres and true categories: occupied cells within one cell of a
    training hit (``surface``), and the free cells the training beams crossed."""
    cells, shape, origin = grid_points(scene.bounds, scene.resolution)
    truth = scene.label_at(cells)
    res = scene.resolution
    hit_pts, _, _, _ = _hits(train, poses)
    flat, _ = _cell_index(hit_pts, origin, res, shape)
    near = np.zeros(shape, dtype=bool)
    near.ravel()[flat] = True
    near = ndimage.binary_dilation(near, np.ones((3,) * len(shape), dtype=bool)).ravel()
    surface = near & (truth > 0)
    crossed = np.zeros(int(np.prod(shape)), dtype=bool)
    for s, pose in zip(train, poses, strict=True):
        valid = s.valid_mask()
        r = np.where(s.hit_mask(), s.ranges, s.sensor.max_range)[valid]
        b = s.bearings[valid]
        steps = np.arange(0.5 * res, r.max(), 0.5 * res)
        t = steps[None, :] * np.ones((len(r), 1))
        ok = t < (r[:, None] - res)
        bb = np.repeat(b[:, None] if b.ndim == 1 else b[:, None, :], len(steps), axis=1)
        p = beam_points(pose, s.mount, t[ok], bb[ok])
        f, _ = _cell_index(p, origin, res, shape)
        crossed[f] = True
    free = crossed & (truth == 0)
    return cells, truth, surface, free


# -- maps -----------------------------------------------------------------------------------
def _conditional(proba: np.ndarray) -> np.ndarray:
    cls = proba[:, 1:]
    return cls / cls.sum(axis=1, keepdims=True)


def _score(y, proba):
    s = semantic_scores(y, np.clip(proba, 0.0, 1.0))
    return {k: s[k] for k in ("miou", "accuracy", "nll", "ece")}


def run_scene(scene: Scene, gp_variants: bool = True) -> list[tuple[str, dict, float]]:
    n = len(scene.true)
    held = np.arange(n) % HOLD_OUT == HOLD_OUT - 1
    train = [s for s, h in zip(scene.noisy, held, strict=True) if not h]
    train_poses = scene.true_poses[~held]
    test_true = [s for s, h in zip(scene.true, held, strict=True) if h]
    test_noisy = [s for s, h in zip(scene.noisy, held, strict=True) if h]
    t0 = time.perf_counter()
    cells, truth, surface, free = scored_cells(scene, train, train_poses)
    code = {c: k + 1 for k, c in enumerate(scene.classes)}
    to_cat = np.vectorize(lambda c: code.get(int(c), 0))
    surface_y = to_cat(truth[surface])
    full = surface | free
    full_y = to_cat(truth[full])
    # held-out hits: the told end points, the true classes, and the noisy labels given there
    h_pts, _, h_true, _ = _hits(test_true)
    h_prob = np.vstack([s.label_probabilities[s.hit_mask()] for s in test_noisy])
    h_y = to_cat(h_true) - 1
    print(
        f"{scene.name}: {n} scans ({held.sum()} held out), {surface.sum()} surface cells, "
        f"{free.sum()} free cells, {len(h_pts)} held-out hits ({time.perf_counter() - t0:.0f} s)"
    )
    rows = []
    rows.append(
        ("network (noisy labels)", {"held-out hits": _score(h_y, h_prob)}, 0.0)
    )  # argmax of the probabilities is the noisy label
    full_x = cells[full]

    def score_all(name, proba_fn, seconds):
        res = {}
        p_full = proba_fn(full_x)
        res["full"] = _score(full_y, p_full)
        occupied = full_y > 0
        p_occ = np.clip(1.0 - p_full[:, 0], 1e-12, 1 - 1e-12)
        res["full"]["occ_nll"] = float(
            -np.mean(np.where(occupied, np.log(p_occ), np.log1p(-p_occ)))
        )
        res["full"]["iou"] = semantic_scores(full_y, np.clip(p_full, 0, 1))["iou"]
        idx = np.flatnonzero(surface[full])
        res["surface"] = _score(surface_y - 1, _conditional(p_full[idx]))
        res["held-out hits"] = _score(h_y, _conditional(proba_fn(h_pts)))
        rows.append((name, res, seconds))
        print(f"  {name}: {seconds:.0f} s", {m: round(v["miou"], 3) for m, v in res.items()})

    # the semantic GP: the occupancy map's probability once, each variant's classes on it
    t = time.perf_counter()
    occ = GPOccupancyMap(random_state=0).fit(train)
    t_occ = time.perf_counter() - t
    t = time.perf_counter()
    p_occ = {"full": occ.predict_proba(full_x), "hits": occ.predict_proba(h_pts)}
    t_occ_predict = time.perf_counter() - t
    print(
        f"  occupancy map: fit {t_occ:.0f} s, predict {t_occ_predict:.0f} s, {occ.kernel_}, "
        f"noise {occ.noise_:.3f}"
    )
    one_hot = {"use_probabilities": False}
    variants = [
        ("GP", one_hot),
        ("GP, labels' noise left out", {**one_hot, "label_noise": False}),
        ("GP, probabilities in", {}),
    ]
    if gp_variants:
        se = SquaredExponentialKernel(0.25, 0.3, (1e-3, 100.0), (0.05, 3.0))
        variants += [
            ("GP, gamma fixed at 1", {**one_hot, "gamma_bounds": (1.0, 1.0)}),
            ("GP, gamma free in [0.01, 100]", {**one_hot, "gamma_bounds": (0.01, 100.0)}),
            ("GP, clip link", {**one_hot, "link": "clip"}),
            ("GP, beta 5 (uncalibrated)", {**one_hot, "calibrate": False}),
            ("GP, own SE kernel", {**one_hot, "kernel": se}),
        ]
    for k_variant, (name, kw) in enumerate(variants):
        t = time.perf_counter()
        kw = dict(kw)
        bounds = kw.pop("gamma_bounds", semantic.GAMMA_BOUNDS)
        kept, semantic.GAMMA_BOUNDS = semantic.GAMMA_BOUNDS, bounds
        try:
            model = SemanticGPMap(occ, **{"classes": scene.classes, **kw}).fit(train)
        finally:
            semantic.GAMMA_BOUNDS = kept
        fit_s = time.perf_counter() - t
        print(
            f"    {name}: {model.kernel_}, noise {model.noise_:.3f}, link {model.beta_:.3g} "
            f"gamma {model.gamma_:.3g} ({model.calibration_}), {len(model.hits_)} hits, "
            f"fit {fit_s:.0f} s"
        )

        def proba(x, model=model):
            p = p_occ["full"] if x is full_x else p_occ["hits"]
            q = model.predict_class_proba(x)
            return np.column_stack([1.0 - p, p[:, None] * q])

        if k_variant == 0:  # the same numbers as the model's own predict_proba
            some = full_x[:: max(1, len(full_x) // 300)]
            pick = np.arange(len(full_x))[:: max(1, len(full_x) // 300)]
            want = np.column_stack(
                [
                    1 - p_occ["full"][pick],
                    p_occ["full"][pick, None] * model.predict_class_proba(some),
                ]
            )
            np.testing.assert_allclose(model.predict_proba(some), want, atol=1e-12)
        t = time.perf_counter()
        score_all(name, proba, t_occ + t_occ_predict + fit_s + time.perf_counter() - t)
    # the baselines
    pts, org, lab, _ = _hits(train)
    for ell in BKI_SUPPORTS:
        t = time.perf_counter()
        bki = SemanticBKIBaseline(resolution=scene.resolution, ell=ell, classes=scene.classes)
        bki.fit(pts, lab, org)
        score_all(f"S-BKI ell {ell}", bki.predict_proba, time.perf_counter() - t)
    t = time.perf_counter()
    csm = SemanticCSMBaseline(
        resolution=scene.resolution, free_resolution=scene.resolution, classes=scene.classes
    )
    csm.fit(pts, lab, org)
    score_all("S-CSM", csm.predict_proba, time.perf_counter() - t)
    return rows


def print_table(scene: Scene, rows) -> None:
    print(f"\n{scene.name}: {', '.join(f'{k + 1} {c}' for k, c in enumerate(scene.names))}")
    header = f"{'map':34s}"
    for part in ("surface", "full", "held-out hits"):
        header += f" | {part:^27s}"
    print(header + " | occ NLL |    s")
    print(f"{'':34s}" + " | mIoU   acc    NLL    ECE " * 3 + "| (full)  |")
    for name, res, seconds in rows:
        line = f"{name:34s}"
        for part in ("surface", "full", "held-out hits"):
            s = res.get(part)
            if s is None:
                line += " | " + " " * 26
            else:
                line += f" | {s['miou']:.3f}  {s['accuracy']:.3f}  {s['nll']:.3f}  {s['ece']:.3f}"
        occ = res.get("full", {}).get("occ_nll")
        line += " |  " + ("     " if occ is None else f"{occ:.3f}") + "  "
        print(line + f" | {seconds:5.1f}")
    print("  full IoU per category (0 free):")
    for name, res, _ in rows:
        if "full" in res:
            print(f"    {name:32s}", np.round(res["full"]["iou"], 3))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scene", choices=("floorplan", "street", "rooms", "all"), default="all")
    parser.add_argument("--rooms-spacing", type=float, default=1.5)
    parser.add_argument(
        "--variants", action="store_true", help="also the clip link, beta 5 and an SE kernel"
    )
    args = parser.parse_args()
    makers = {
        "floorplan": floorplan_scene,
        "street": street_scene,
        "rooms": lambda: rooms_scene(0, args.rooms_spacing),
    }
    names = list(makers) if args.scene == "all" else [args.scene]
    tables = []
    start = time.perf_counter()
    for name in names:
        scene = makers[name]()
        tables.append((scene, run_scene(scene, args.variants)))
    for scene, rows in tables:
        print_table(scene, rows)
    print(f"\n{time.perf_counter() - start:.0f} s in all")


if __name__ == "__main__":
    main()
