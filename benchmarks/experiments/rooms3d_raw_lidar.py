"""Raw-density LiDAR on the simulated rooms: ``N`` scans of the 64-ring LiDAR
(``sim.rooms3d.LIDAR64``: 65,536 beams a scan, 2 % dropouts, 0.1 % late returns) along the
rooms' path, mapped by gpom with its defaults, by OctoMap and by BGKOctoMap, every voxel scored
against the truth; seconds and peak memory (with the worker processes).

``python benchmarks/experiments/rooms3d_raw_lidar.py [N] [SPACING]`` (default 10 scans 0.5 m
apart); results in ``docs/3d.md``.
"""

import json
import sys
import time

from gpom import GPOccupancyMap
from gpom.baselines.bgk import BGKBaseline
from gpom.baselines.octomap import OctoMapBaseline
from gpom.bench.measure import measure
from gpom.core.grid import grid_points
from gpom.demos.common import score
from gpom.sim import rooms3d


def main(n: int = 10, spacing: float = 0.5, resolution: float = 0.2) -> None:
    world = rooms3d.rooms(0)
    poses = rooms3d.path_poses(world, spacing)[:n]
    scans = rooms3d.simulate(world, poses, rooms3d.LIDAR64, rng=0)
    cells, shape, origin = grid_points(world.extent, resolution)
    truth = world.truth_at(origin, resolution, shape)
    beams = sum(s.n_beams for s in scans)
    out = {"scans": len(scans), "beams": beams, "resolution": resolution}

    def gp():
        m = GPOccupancyMap(n_jobs=2).fit(scans)
        return m, m.grid(world.extent, resolution)

    (model, grid), seconds, peak = measure(gp, workers=True, every=0.2)
    out["gpom"] = {**score(truth, grid.probability)[0], "seconds": round(seconds, 1)}
    out["gpom"]["peak_mb"] = round(peak)
    out["gpom"]["training_points"] = len(model.training_)
    print(json.dumps(out["gpom"], default=float), flush=True)
    for name, make in (
        ("octomap", lambda: OctoMapBaseline(resolution, prob_miss=0.4).fit(scans, world.extent)),
        ("bgk", lambda: BGKBaseline(resolution, ell=0.5).fit(scans)),
    ):
        start = time.perf_counter()
        p = make().predict_proba(cells).reshape(shape)
        out[name] = {**score(truth, p)[0], "seconds": round(time.perf_counter() - start, 1)}
    print(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main(*(float(a) if "." in a else int(a) for a in sys.argv[1:]))
