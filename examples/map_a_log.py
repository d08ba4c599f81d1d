"""Map a log (CARMEN, g2o, ROS bag, PCD folder, KITTI sequence) from Python and write the map as
ROS map_server files (2-D) and arrays.

    python examples/map_a_log.py LOG [OUT]

The same as ``gpom map LOG --out OUT --outputs map_server,npz``, step by step.
"""

import sys
from pathlib import Path

from gpom import GPOccupancyMap
from gpom.io import read_log
from gpom.io.outputs import write_outputs


def main(log_path: str, out: str = "example-map", resolution: float = 0.2) -> Path:
    log = read_log(log_path)  # the format is guessed from the content
    print(f"{log_path}: {len(log.scans)} scans ({log.format})")
    model = GPOccupancyMap().fit(log.scans)  # hyperparameters, tiles, calibration
    grid = model.grid(resolution=resolution)  # the training data's extent
    print(f"{grid.shape} cells; occupied {(grid.classes == 1).mean():.1%}")
    outputs = ["map_server", "npz"] if grid.dim == 2 else ["npz"]
    Path(out).mkdir(parents=True, exist_ok=True)
    files = write_outputs(out, grid, outputs, trajectory=log.poses[:, : grid.dim])
    for kind, paths in files.items():
        print(kind, *paths)
    return Path(out)


if __name__ == "__main__":
    main(*sys.argv[1:])
