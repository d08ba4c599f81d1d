"""``gpom map --hold-out 4`` on labelled simulated 3-D scans: the semantic GP against S-BKI and
S-CSM at held-out points, as ``score.json`` reports them.

Two folders of :func:`gpom.sim.rooms3d.rooms` scans, written into ``--work``:

* ``sparse/``: twelve sparse scans along the path (8 rings of 90 beams, 20 m), three classes
  (floor 1, wall 2, the rest 3), as ASCII PCD files with a ``label`` field (la3dm's layout);
  mapped with ``--hold-out-protocol scans`` (every 4th scan held out) and ``points`` (every 4th
  beam of every scan held out);
* ``scan/``: one dense LiDAR scan (64 rings from -25 to +15 degrees, 1,024 beams a ring, 20 m),
  the world's eight classes as SemanticKITTI raw ids, in SemanticKITTI's layout
  (``velodyne/000000.bin``, ``labels/000000.label``, ``poses.txt``, a ``semantic-kitti.yaml``
  class file beside it); mapped with ``--hold-out-protocol points`` (every 4th point held out).

The labels are the simulator's true classes (human labels; ``--noisy``: the labels a network
would give, :func:`gpom.sim.labels.noisy_labels`). Each run is ``gpom map DIR --hold-out 4
--hold-out-protocol P --resolution 0.2 --workers W``, timed as a whole; the table lists the
occupancy AUC (GP at the points, BGKOctoMap) and the semantic mIoU, accuracy, NLL and ECE of the
GP, S-BKI (its best support) and S-CSM.

``python benchmarks/experiments/semantic_hold_out.py --work /tmp/semantic-hold-out``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from gpom.core.geometry import beam_points, rotation_matrix
from gpom.io.pcd import rpy_quaternion
from gpom.sim import rooms3d
from gpom.sim.labels import noisy_labels

#: SemanticKITTI raw ids for the rooms' classes (floor road, wall building, ceiling other-
#: structure, box other-object, pillar pole, table other-object, ramp sidewalk, other).
RAW_IDS = {1: 40, 2: 50, 3: 52, 4: 99, 5: 80, 6: 99, 7: 48, 8: 99}
CLASS_FILE = """\
labels: {0: unlabeled, 40: road, 48: sidewalk, 50: building, 52: other-structure, 80: pole,
  99: other-object}
color_map: {0: [0, 0, 0], 40: [255, 0, 255], 48: [75, 0, 75], 50: [0, 200, 255],
  52: [0, 150, 255], 80: [150, 240, 255], 99: [255, 255, 50]}
learning_map: {0: 0, 40: 1, 48: 2, 50: 3, 52: 4, 80: 5, 99: 6}
learning_map_inv: {0: 0, 1: 40, 2: 48, 3: 50, 4: 52, 5: 80, 6: 99}
ignore: 0
"""


def _pattern(rings: int, azimuths: int, low: float, high: float, name: str):
    az, el = np.meshgrid(
        np.linspace(-np.pi, np.pi, azimuths, endpoint=False),
        np.radians(np.linspace(low, high, rings)),
    )
    angles = np.column_stack([az.ravel(), el.ravel()])
    return rooms3d.BeamPattern(angles, rooms3d.LIDAR16.sensor, name)


def write_sparse(folder: Path, noisy: bool) -> Path:
    """Twelve sparse labelled scans (three classes) as ASCII PCD files."""
    folder.mkdir(parents=True, exist_ok=True)
    world = rooms3d.rooms(0)
    poses = rooms3d.path_poses(world, 0.8)[:12]
    scans = rooms3d.simulate(world, poses, _pattern(8, 90, -15, 15, "sparse"), rng=0)
    if noisy:
        scans = noisy_labels(scans, "rooms", 0)
    for k, s in enumerate(scans, start=1):
        hit = s.hit_mask()
        pts = beam_points(s.pose, s.mount, s.ranges[hit], s.bearings[hit])
        label = np.select([s.labels[hit] == 1, s.labels[hit] == 2], [1, 2], 3)
        view = " ".join(f"{v:.9g}" for v in (*s.pose[:3], *rpy_quaternion(s.pose[3:])))
        head = (
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U\n"
            f"COUNT 1 1 1 1\nWIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT {view}\n"
            f"POINTS {len(pts)}\nDATA ascii\n"
        )
        rows = "".join(
            f"{x:.6f} {y:.6f} {z:.6f} {c}\n" for (x, y, z), c in zip(pts, label, strict=True)
        )
        (folder / f"rooms_{k:02d}.pcd").write_text(head + rows)
    return folder


def write_scan(folder: Path, noisy: bool) -> Path:
    """One dense labelled LiDAR scan in SemanticKITTI's layout, with its class file."""
    (folder / "velodyne").mkdir(parents=True, exist_ok=True)
    (folder / "labels").mkdir(exist_ok=True)
    world = rooms3d.rooms(0)
    pose = rooms3d.path_poses(world, 0.8)[4]
    (s,) = rooms3d.simulate(world, pose[None], _pattern(64, 1024, -25, 15, "lidar64"), rng=0)
    if noisy:
        (s,) = noisy_labels([s], "rooms", 0)
    hit = s.hit_mask()
    local = beam_points(np.zeros(6), np.zeros(6), s.ranges[hit], s.bearings[hit])
    np.column_stack([local, np.zeros(len(local))]).astype("<f4").tofile(
        folder / "velodyne" / "000000.bin"
    )
    ids = np.array([RAW_IDS[int(c)] for c in s.labels[hit]], dtype=np.uint32)
    ids.astype("<u4").tofile(folder / "labels" / "000000.label")
    T = np.eye(4)[:3]
    T[:, :3] = rotation_matrix(s.pose[3:])
    T[:, 3] = s.pose[:3]
    (folder / "poses.txt").write_text(" ".join(f"{v:.9g}" for v in T.ravel()) + "\n")
    (folder.parent / "semantic-kitti.yaml").write_text(CLASS_FILE)
    return folder


def run(folder: Path, out: Path, protocol: str, workers: int, classes: Path | None) -> dict:
    argv = [sys.executable, "-m", "gpom", "-q", "map", str(folder), "--out", str(out)]
    argv += ["--hold-out", "4", "--hold-out-protocol", protocol, "--resolution", "0.2"]
    argv += ["--workers", str(workers), "--set", "outputs=[npz]"]
    if classes is not None:
        argv += ["--classes", str(classes)]
    start = time.perf_counter()
    subprocess.run(argv, check=True)
    seconds = time.perf_counter() - start
    summary = json.loads((out / "summary.json").read_text())
    return {"wall_s": seconds, "score": summary["score"], "seconds": summary["seconds"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--work", type=Path, default=Path("semantic-hold-out"))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--noisy", action="store_true", help="the network's labels, not the truth")
    args = parser.parse_args()
    work = args.work
    sparse = write_sparse(work / "sparse", args.noisy)
    scan = write_scan(work / "scan", args.noisy)
    runs = {
        "12 sparse scans, every 4th scan (scans)": (sparse, "scans", None),
        "12 sparse scans, every 4th beam (points)": (sparse, "points", None),
        "one dense scan, every 4th point (points)": (scan, "points", work / "semantic-kitti.yaml"),
    }
    for k, (label, (folder, protocol, classes)) in enumerate(runs.items()):
        r = run(folder, work / f"out{k}", protocol, args.workers, classes)
        sc, sem = r["score"], r["score"]["semantic"]
        print(
            f"\n{label}: {r['wall_s']:.1f} s (map + query + score; semantic fit + score "
            f"{r['seconds'].get('semantic', 0) + r['seconds'].get('score_semantic', 0):.1f} s); "
            f"{sem['n_hits']:,} labelled hits, {sem['n_free']:,} free test points"
        )
        print(
            f"  occupancy AUC: GP {sc['gp_points']['auc']:.3f}, BGK {sc['bgk']['auc']:.3f}; "
            f"NLL: GP {sc['gp_points']['nll']:.3f}, BGK {sc['bgk']['nll']:.3f}"
        )
        for key, name in (("gp", "GP"), ("s_bki", "S-BKI"), ("s_csm", "S-CSM")):
            m = sem[key]
            at = f" (ell {m['ell']:g})" if "ell" in m else ""
            print(
                f"  {name + at:16s} mIoU {m['miou']:.3f}  acc {m['accuracy']:.3f}  "
                f"NLL {m['nll']:.3f}  ECE {m['ece']:.3f}  {m['seconds']:.1f} s"
            )


if __name__ == "__main__":
    main()
