"""``gpom demo 3d`` on a coarse grid and a sparse path: it runs, scores every map against the
truth and writes its metrics."""

import json

import pytest

import gpom.demos.rooms3d as demo
from gpom.core.scan import SensorModel
from gpom.sim import rooms3d


def test_demo_3d_scores_the_gp_and_the_baselines(tmp_path, monkeypatch):
    pytest.importorskip("octomap")
    # few scans of few beams, exact ranges (one quadrature node an input): a small test
    monkeypatch.setattr(demo, "SPACING", {"lidar16": 5.0, "depth": 5.0})
    monkeypatch.setattr(demo, "BGK_SUPPORTS", (0.5,))
    for name, step, reach in (("LIDAR16", 24, 20.0), ("DEPTH", 14, 8.0)):
        full = getattr(rooms3d, name)
        sensor = SensorModel(range_std=0.0, max_range=reach, name=full.name)
        monkeypatch.setattr(
            rooms3d, name, rooms3d.BeamPattern(full.angles[::step], sensor, full.name)
        )
    metrics = demo.run_rooms3d(tmp_path, resolution=0.5, figures=False)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["voxels"] == 24 * 12 * 6
    for sensor in ("lidar16", "depth"):
        row = saved[sensor]
        assert {"gp", "octomap", "bgk"} <= set(row)
        assert 0.5 < row["gp"]["auc"] <= 1.0 and row["bgk"]["setting"]["ell"] == 0.5
    dead = saved["dead_reckoned"]
    assert dead["median_position_std_m"] > 0
    assert {"gp_pose_uncertainty", "gp_told_exact"} <= set(dead)
    assert len(metrics["_rows"]) == 8
