"""A semantic map from labels a segmentation network got wrong: a simulated floor plan (walls,
door frames, furniture, pillars) scanned along its corridor, each hit's class swapped as a
network's would be (10-20 % wrong, more at range and on class borders), written as a CARMEN log
with ``LABELS`` lines and a class file, then mapped by ``gpom map``.

    python examples/semantic_floor_plan.py [OUT]

``OUT/map/semantic.png`` is the map's classes coloured by the class file; ``OUT/map/score.json``
scores the map on held-out scans beside S-BKI and S-CSM.
"""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from gpom.config import MapConfig
from gpom.core.scan import SensorModel
from gpom.io import Log, write_carmen
from gpom.pipeline import map_log
from gpom.sim.floorplans import FLOORPLAN_CLASSES, floor_plan
from gpom.sim.labels import noisy_labels
from gpom.sim.laser import poses_along, simulate_scans

COLOURS = {1: [90, 90, 90], 2: [230, 120, 30], 3: [40, 120, 200], 4: [200, 40, 60]}


def main(out: str = "semantic-floor-plan", spacing: float = 0.5, seed: int = 0) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    world = floor_plan(seed)
    x0, y0, x1, y1 = world.regions["corridor"]
    y = 0.5 * (y0 + y1)
    poses = poses_along(np.array([[x0 + 0.8, y], [x1 - 0.8, y]]), spacing)
    sensor = SensorModel(range_std=0.02, max_range=8.0)
    scans = simulate_scans(world, poses, sensor, 180, 2 * np.pi, rng=seed)
    scans = noisy_labels(scans, "floorplan", seed)  # what a network would say
    scans = [replace(s, timestamp=float(k)) for k, s in enumerate(scans)]
    log_path = out / "floor_plan.log"
    write_carmen(Log(scans, source="floor plan", format="carmen", sensor=sensor), log_path)
    classes = out / "classes.yaml"
    table = {k: {"name": name, "color": COLOURS[k]} for k, name in FLOORPLAN_CLASSES.items()}
    classes.write_text(yaml.safe_dump({"classes": table}))
    config = MapConfig(
        log=str(log_path),
        out=str(out / "map"),
        classes=str(classes),
        hold_out=4,
        outputs=["npz", "figures"],
    )
    result = map_log(config)
    print(f"{len(scans)} scans -> {out / 'map'}")
    for kind, paths in result.files.items():
        print(kind, *(p.name for p in paths))
    return out / "map"


if __name__ == "__main__":
    main(*sys.argv[1:])
