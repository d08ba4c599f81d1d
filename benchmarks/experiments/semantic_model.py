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

The scenes, the split and the scores are ``gpom.demos.semantic``'s (``gpom demo semantic`` runs
the GP as it comes against the same baselines, over every cell too). Scored
(``gpom.evaluation.semantic``): mIoU, accuracy, NLL of the true class, top-label ECE,

* ``surface``: the occupied truth cells (voxels) within one cell of a training hit, their true
  class against ``P(k | occupied)`` (each map's class columns renormalised): the semantics alone;
* ``seen``: those and the free truth cells the training beams crossed, as class ``free``,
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

import numpy as np

from gpom.core import semantic
from gpom.core.mapper import GPOccupancyMap
from gpom.core.semantic import SemanticGPMap
from gpom.demos.semantic import (
    SCENE_SETTINGS,
    SemanticScene,
    baseline_rows,
    floorplan_scene,
    rooms_scene,
    scene_test,
    street_scene,
)
from gpom.kernels import SquaredExponentialKernel


def run_scene(scene: SemanticScene, gp_variants: bool = True) -> list[tuple[str, dict, float]]:
    t0 = time.perf_counter()
    test = scene_test(scene, every_cell=False)  # the seen cells only: each variant queries them
    full_x, h_pts = test.cells, test.hits
    n = len(scene.true)
    print(
        f"{scene.name}: {n} scans ({n - len(test.train)} held out), {test.surface.sum()} surface "
        f"cells, {(~test.surface).sum()} free cells, {len(h_pts)} held-out hits "
        f"({time.perf_counter() - t0:.0f} s)"
    )
    rows = [("network (noisy labels)", test.score_network(), 0.0)]
    train = test.train

    def score_all(name, proba_fn, seconds):
        res = test.score(proba_fn(full_x), proba_fn(h_pts))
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
    for name, res, seconds, _ in baseline_rows(scene, test):
        rows.append((name, res, seconds))
        print(f"  {name}: {seconds:.1f} s", {m: round(v["miou"], 3) for m, v in res.items()})
    return rows


def print_table(scene: SemanticScene, rows) -> None:
    print(f"\n{scene.name}: {', '.join(f'{k + 1} {c}' for k, c in enumerate(scene.names))}")
    header = f"{'map':34s}"
    for part in ("surface", "seen", "held-out hits"):
        header += f" | {part:^27s}"
    print(header + " | occ NLL |    s")
    print(f"{'':34s}" + " | mIoU   acc    NLL    ECE " * 3 + "| (seen)  |")
    for name, res, seconds in rows:
        line = f"{name:34s}"
        for part in ("surface", "seen", "held-out hits"):
            s = res.get(part)
            if s is None:
                line += " | " + " " * 26
            else:
                line += f" | {s['miou']:.3f}  {s['accuracy']:.3f}  {s['nll']:.3f}  {s['ece']:.3f}"
        occ = res.get("seen", {}).get("occ_nll")
        line += " |  " + ("     " if occ is None else f"{occ:.3f}") + "  "
        print(line + f" | {seconds:5.1f}")
    print("  seen IoU per category (0 free):")
    for name, res, _ in rows:
        if "seen" in res:
            iou = [np.nan if v is None else v for v in res["seen"]["iou"]]
            print(f"    {name:32s}", np.round(iou, 3))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scene", choices=("floorplan", "street", "rooms", "all"), default="all")
    parser.add_argument("--rooms-spacing", type=float, default=SCENE_SETTINGS["rooms"]["spacing"])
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
