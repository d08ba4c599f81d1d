"""Which voxels of a 3-D map no ray reached, and two rules that could call them unsure: the
latent variance against the prior's, and the distance to the nearest training point.

The simulated rooms (``gpom.sim.rooms3d``, seed 0, 0.2 m voxels, the defaults) are mapped from
each sensor of ``gpom demo 3d``; a voxel is *seen* when a sensor could see it from some pose
(``World3D.visible``: in range, in the field of view, no solid between; its surface voxel
included). For each rule and threshold: the share of the unseen voxels the map still classifies
(free or occupied), the share of the seen ones it turns unsure, and the accuracy of the seen
voxels it still classifies. ``python benchmarks/experiments/unseen_space.py``; results in
``docs/3d.md`` ("Space no ray reached").
"""

import time

import numpy as np

from gpom import GPOccupancyMap
from gpom.core.calibration import prior_variance
from gpom.core.grid import grid_points
from gpom.demos.rooms3d import SPACING
from gpom.sim import rooms3d


def main() -> None:
    world = rooms3d.rooms(0)
    res = 0.2
    cells, shape, origin = grid_points(world.extent, res)
    truth = world.truth_at(origin, res, shape).ravel()
    for pattern in (rooms3d.LIDAR16, rooms3d.DEPTH):
        poses = rooms3d.path_poses(world, SPACING[pattern.name])
        scans = rooms3d.simulate(world, poses, pattern, rng=0)
        t = time.perf_counter()
        m = GPOccupancyMap(random_state=0).fit(scans)
        g = m.grid(world.extent, res)
        seen = world.visible(poses, pattern, cells, tol=res)
        ratio = g.variance.ravel() / prior_variance(m)
        dist, _ = m.tree_.query(cells, k=1)
        cls = g.classes.ravel()
        print(
            f"{pattern.name}: {len(scans)} scans, fit and grid {time.perf_counter() - t:.0f} s, "
            f"seen {seen.mean():.3f} of the voxels; unseen voxels classified now "
            f"{(cls[~seen] != 2).mean():.3f} (occupied {(cls[~seen] == 1).mean():.3f})"
        )
        print(
            "  variance / prior, percentiles 5/25/50 of the unseen:",
            np.percentile(ratio[~seen], [5, 25, 50]).round(3),
            "50/75/95 of the seen:",
            np.percentile(ratio[seen], [50, 75, 95]).round(3),
        )
        rules = [(f"variance >= {k} prior", ratio >= k) for k in (0.01, 0.015, 0.02, 0.03, 0.05)]
        rules += [(f"distance > {d} m", dist > d) for d in (0.2, 0.3, 0.4, 0.5)]
        for name, unsure in rules:
            left = (~unsure[~seen] & (cls[~seen] != 2)).mean()
            lost = (unsure[seen] & (cls[seen] != 2)).mean()
            kept = (~unsure[seen]) & (cls[seen] != 2)
            accuracy = ((cls[seen] == 1) == truth[seen])[kept].mean()
            print(
                f"  {name:22s} unseen still classified {left:.3f}, seen turned unsure "
                f"{lost:.3f}, accuracy of the seen classified {accuracy:.3f}"
            )


if __name__ == "__main__":
    main()
