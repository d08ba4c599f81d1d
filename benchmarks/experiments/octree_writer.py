"""Seconds and memory of writing a 3-D map's OctoMap files.

``python benchmarks/experiments/octree_writer.py MAP.npz OUT`` reads a map written by
``gpom map`` (``map.npz``, dense or blocks), writes ``OUT/map.ot`` and ``OUT/map.bt`` with
``gpom.io.octree.write_octree`` and prints the seconds, the process's peak resident memory
after reading the map and after writing (``getrusage``) and the files' MD5 digests (to compare
two versions of the writer byte for byte). Results in ``docs/3d.md`` ("Outputs").
"""

import hashlib
import resource
import sys
import time
from pathlib import Path

from gpom.io.octree import write_octree
from gpom.io.outputs import load_npz


def _peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux


def main(path: str, out: str) -> None:
    grid = load_npz(path)
    print(f"{path}: {getattr(grid, 'cells', '?')} voxels; peak {_peak_gb():.2f} GB after reading")
    Path(out).mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    files = write_octree(out, grid)
    print(f"written in {time.perf_counter() - start:.1f} s; peak {_peak_gb():.2f} GB")
    for f in files:
        print(f"  {f.name} {f.stat().st_size} bytes md5 {hashlib.md5(f.read_bytes()).hexdigest()}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
