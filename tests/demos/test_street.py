"""The street demo end to end on a small world, and the command line around it."""

import json

import numpy as np
import pytest

from gpom.cli import main
from gpom.demos import SCENES, run_demo, run_street, run_town
from gpom.sim.visibility import OCCLUDED_KINDS
from gpom.sim.worlds import World


@pytest.fixture(scope="module")
def small_world():
    path = np.array([[2.0, 10.0], [28.0, 10.0]])
    w = World.empty((0, 0, 30, 20), 0.05, paths={"vehicle": path}, name="small")
    w.fill_rectangle(4, 13, 12, 18).fill_rectangle(15, 2, 24, 6).fill_rectangle(17, 12.5, 19, 14)
    w.features = {  # the two big blocks are buildings, the small one a parked car
        "buildings": np.array([[4, 13, 12, 18], [15, 2, 24, 6]], dtype=float),
        "parked_cars": np.array([[17, 12.5, 19, 14]], dtype=float),
    }
    return w


def test_street_demo_on_a_small_world(small_world, tmp_path):
    fast = dict(max_points=200, quadrature_points=2, n_restarts=0)
    m = run_street(tmp_path, seed=0, resolution=0.25, world=small_world, mapper_params=fast)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    for regime in ("dense", "sparse"):
        r = saved[regime]
        assert set(r) == {
            "gp",
            "grid",
            "oracle",
            "coverage",
            "occluded",
            "gp_thresholds",
            "n_scans",
            "n_training_points",
        }
        for method in ("gp", "grid"):
            assert 0.5 < r[method]["auc"] <= 1.0
            assert 0.0 <= r[method]["fpr_at_tpr95"] <= 1.0
            # calibration against the truth, as gpom.evaluation computes it
            assert r[method]["nll"] > 0 and 0.0 <= r[method]["brier"] <= 1.0
            assert 0.0 <= r[method]["ece"] <= r[method]["max_calibration_gap"] <= 1.0
        # what the sensor reached: the buildings' insides are hidden, and the grid says 0.5 there
        cov, occ = r["coverage"], r["occluded"]
        assert 0.5 < cov["occupied_near_hits"] <= 1.0
        assert 0.0 < cov["occluded_cells"] <= cov["unobserved_cells"] < 1.0
        assert set(occ) == {*OCCLUDED_KINDS, "all", "between_beams"}
        assert occ["buildings"]["cells"] > 0 and occ["buildings"]["occupied_share"] > 0.9
        assert occ["all"]["cells"] == sum(occ[k]["cells"] for k in OCCLUDED_KINDS)
        assert occ["all"]["grid_correct_p05"] == 0.0  # never observed: p = 0.5
        assert 0.0 <= occ["all"]["gp_classes_correct"] <= occ["all"]["gp_correct_p05"] <= 1.0
        assert r["oracle"]["auc"] >= max(r["gp"]["auc"], r["grid"]["auc"]) - 1e-9
        # sparse scans leave holes that the grid scores at 0.5 and the GP fills in
        assert saved["sparse"]["gp"]["auc"] > saved["sparse"]["grid"]["auc"]
    assert saved["scene"] == "street" and saved["resolution"] == 0.25 and saved["seconds"] > 0
    assert m["dense"]["n_scans"] > m["sparse"]["n_scans"]
    for name in (
        "truth",
        "dense_grid",
        "dense_gp_probability",
        "dense_gp_classes",
        "dense_gp_variance",
        "dense_roc",
        "sparse_roc",
    ):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
    assert not list(tmp_path.glob("*.tmp*"))


def test_town_is_a_second_scene(small_world, tmp_path):
    assert SCENES["street"] is run_street and SCENES["town"] is run_town
    fast = dict(max_points=100, quadrature_points=2, n_restarts=0)
    m = run_town(tmp_path, resolution=0.5, world=small_world, mapper_params=fast, figures=False)
    assert m["scene"] == "town" and json.loads((tmp_path / "metrics.json").read_text())["dense"]


def test_cli_version_and_errors(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert "gpom" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["demo", "nowhere", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'nowhere'" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
    with pytest.raises(Exception, match="unknown"):
        run_demo("nowhere", tmp_path)
