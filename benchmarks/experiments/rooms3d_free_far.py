"""``free_far`` on the simulated rooms: the 16-ring LiDAR (45 scans), the depth camera (89) and
the raw 64-ring LiDAR (10 scans 0.5 m apart), mapped with the defaults and with free samples
thinning out past ``free_far`` metres from each beam's end, every 0.2 m voxel scored against
the truth. ``python benchmarks/experiments/rooms3d_free_far.py``; results in ``docs/3d.md``.
"""

import time

from gpom import GPOccupancyMap
from gpom.core.grid import grid_points
from gpom.demos.common import score
from gpom.demos.rooms3d import SPACING
from gpom.sim import rooms3d


def main() -> None:
    world = rooms3d.rooms(0)
    _, shape, origin = grid_points(world.extent, 0.2)
    truth = world.truth_at(origin, 0.2, shape)
    cases = [
        (p, rooms3d.path_poses(world, SPACING[p.name])) for p in (rooms3d.LIDAR16, rooms3d.DEPTH)
    ]
    cases.append((rooms3d.LIDAR64, rooms3d.path_poses(world, 0.5)[:10]))
    for pattern, poses in cases:
        scans = rooms3d.simulate(world, poses, pattern, rng=0)
        for far in (None, 2.0, 1.0):
            start = time.perf_counter()
            m = GPOccupancyMap(n_jobs=2, random_state=0, free_far=far).fit(scans)
            s = score(truth, m.grid(world.extent, 0.2).probability)[0]
            print(
                f"{pattern.name} ({len(scans)} scans) free_far {far}: "
                f"{time.perf_counter() - start:.1f} s, {len(m.training_)} points, "
                f"AUC {s['auc']:.3f} FPR95 {s['fpr_at_tpr95']:.3f} NLL {s['nll']:.3f} "
                f"ECE {s['ece']:.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
