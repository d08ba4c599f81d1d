"""What limits the semantic GP's scores over every cell of ``gpom demo semantic``'s worlds: the
occupancy map or the classes.

For each scene (seed 0, the demo's scans, labels and held-out scans) the GP is fitted as the demo
fits it and scored over every cell (voxel) three ways: as it comes; with the truth's occupancy
(1 occupied, 0 free) times the GP's ``P(k | occupied)``; with the GP's ``P(occupied)`` times the
true class (the classes' part perfect). Printed also: the occupancy's log loss and ECE over every
cell (occupied against free), and the GP's ``P(k | occupied)`` at the occupied truth cells in
bands of ``rho`` (the share of the class GP's prior variance its hits explain): how often its
top class is right against how sure it is.

``python benchmarks/experiments/semantic_every_cell.py [floorplan street rooms]``
"""

from __future__ import annotations

import itertools
import sys

import numpy as np

from gpom.core.mapper import GPOccupancyMap
from gpom.core.semantic import SemanticGPMap
from gpom.demos.semantic import SEMANTIC_SCENES, scene_test
from gpom.evaluation.semantic import semantic_scores

BANDS = (0.0, 0.01, 0.1, 0.5, 0.8, 0.95, 1.01)


def _scores(y, proba) -> str:
    s = semantic_scores(y, np.clip(proba, 0.0, 1.0))
    return f"mIoU {s['miou']:.3f}  NLL {s['nll']:.3f}  ECE {s['ece']:.3f}"


def _binary_ece(p, occupied, bins=15) -> float:
    conf = np.maximum(p, 1.0 - p)
    right = (p > 0.5) == occupied
    idx = np.clip((conf * bins).astype(int), 0, bins - 1)
    return float(
        sum(
            abs(right[idx == b].mean() - conf[idx == b].mean()) * np.mean(idx == b)
            for b in range(bins)
            if np.any(idx == b)
        )
    )


def main(keys) -> None:
    for key in keys:
        scene = SEMANTIC_SCENES[key](0)
        test = scene_test(scene, every_cell=True)
        occ = GPOccupancyMap(random_state=0).fit(test.train)
        p = occ.grid(scene.bounds, scene.resolution).probability.ravel()
        model = SemanticGPMap(occ, classes=scene.classes, use_probabilities=False).fit(test.train)
        q = model.predict_class_proba(test.cells)
        _, v = model.predict_class_latent(test.cells)
        y, occupied = test.y, test.y > 0
        pc = np.clip(p, 1e-12, 1 - 1e-12)
        print(f"\n{scene.name}: {len(y):,} cells, {occupied.mean():.1%} occupied")
        t = occupied.astype(float)
        exact = q.copy()
        exact[occupied] = 0.0
        exact[occupied, y[occupied] - 1] = 1.0
        for name, a, b in (
            ("GP as it comes", p, q),
            ("true occupancy x GP classes", t, q),
            ("GP occupancy x true classes", p, exact),
        ):
            print(f"  {name + ':':30s} {_scores(y, np.column_stack([1 - a, a[:, None] * b]))}")
        loss = -np.mean(np.where(occupied, np.log(pc), np.log1p(-pc)))
        print(f"  occupancy alone: log loss {loss:.3f}, ECE {_binary_ece(p, occupied):.3f}")
        rho = model._rho(v)
        for lo, hi in itertools.pairwise(BANDS):
            w = occupied & (rho >= lo) & (rho < hi)
            if w.any():
                right = np.mean(np.argmax(q[w], axis=1) == y[w] - 1)
                print(
                    f"  rho [{lo:g}, {min(hi, 1):g}): {w.sum():6d} occupied cells, top class right "
                    f"{right:.3f}, its probability {q[w].max(axis=1).mean():.3f}"
                )


if __name__ == "__main__":
    main(sys.argv[1:] or list(SEMANTIC_SCENES))
