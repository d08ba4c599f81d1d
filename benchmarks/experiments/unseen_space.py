"""Which cells of a map no ray reached, and rules that call them unsure: the one gpom uses (the
latent variance against ``UNSEEN_FLOOR`` times the map's ``variance_floor_``, what seen free
space keeps), and two that were measured before it (the variance against the prior's, the
distance to the nearest training point).

The simulated rooms (``gpom.sim.rooms3d``, seed 0, 0.2 m voxels, the defaults) are mapped from
each sensor of ``gpom demo 3d``; a voxel is *seen* when a sensor could see it from some pose
(``World3D.visible``: in range, in the field of view, no solid between; its surface voxel
included). For each rule and threshold: the share of the unseen voxels the map still classifies
(free or occupied), the share of the seen ones it turns unsure, and the accuracy of the seen
voxels it still classifies. The street of ``gpom demo`` (dense and sparse scans, 0.2 m) is
measured alike in 2-D, its seen cells those some scan could see (``sim.visibility``) or the
occupancy grid's beams crossed. The maps' ``classes`` already apply gpom's rule, so the "now"
figures are the probabilities' classes (the thresholds alone).
``python benchmarks/experiments/unseen_space.py``; results in ``docs/3d.md`` ("Space no ray
reached").
"""

import time

import numpy as np

from gpom import GPOccupancyMap
from gpom.baselines.log_odds import OccupancyGridMap
from gpom.core.calibration import prior_variance
from gpom.core.classifier import classify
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
        cls = classify(g.probability, *g.thresholds).ravel()
        guessed = ~seen & (cls != 2)
        print(f"  unseen voxels classified now: {((cls == 1) == truth)[guessed].mean():.3f} right")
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
        floor = m.variance_floor_ / prior_variance(m)
        rules = [(f"variance >= {k} floor", ratio >= k * floor) for k in (3, 5, 10)]
        rules += [(f"variance >= {k} prior", ratio >= k) for k in (0.01, 0.015, 0.02, 0.03, 0.05)]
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


def street() -> None:
    from gpom.sim import laser, streets
    from gpom.sim.visibility import visible_cells

    world = streets.street(0)
    for regime in ("dense", "sparse"):
        scans = laser.REGIMES[regime].simulate(world, "vehicle", rng=0)
        m = GPOccupancyMap(random_state=0).fit(scans)
        g = m.grid(world.extent, 0.2)
        grid = OccupancyGridMap(0.2).fit(scans, bounds=g.extent)
        seen = visible_cells(world, scans, g.origin, 0.2, g.shape) | grid.observed_
        cls = classify(g.probability, *g.thresholds)
        now = (cls[~seen] != 2).mean()
        truth = world.is_occupied(g.cell_centres()).reshape(g.shape)
        guessed = ~seen & (cls != 2)
        right = ((cls == 1) == truth)[guessed].mean()
        print(
            f"street, {regime}: seen {seen.mean():.3f}; unseen classified now {now:.3f}, "
            f"{right:.3f} of them right"
        )
        for k in (3, 5, 10):
            unsure = g.variance >= k * m.variance_floor_
            left = (~unsure[~seen] & (cls[~seen] != 2)).mean()
            lost = (unsure[seen] & (cls[seen] != 2)).mean()
            print(
                f"  variance >= {k} floor: unseen still classified {left:.3f}, seen lost {lost:.3f}"
            )


if __name__ == "__main__":
    main()
    street()
