"""``gpom demo semantic`` on coarse cells and few scans: every map scored against the truth, the
tables and figures written."""

import json

import numpy as np

import gpom.demos.semantic as demo

FAST = dict(optimize=False, max_points=100, quadrature_points=2, n_restarts=0)


def test_demo_semantic_scores_the_gp_the_baselines_and_the_labels(tmp_path, monkeypatch):
    settings = {k: dict(v) for k, v in demo.SCENE_SETTINGS.items()}
    settings["floorplan"].update(spacing=4.0, beams=60)
    settings["rooms"].update(spacing=4.0, beam_step=8)
    monkeypatch.setattr(demo, "SCENE_SETTINGS", settings)
    metrics = demo.run_semantic(
        tmp_path, resolution=0.4, scenes=("floorplan", "rooms"), mapper_params=FAST
    )
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["scene"] == "semantic" and set(saved["scenes"]) == {"floorplan", "rooms"}
    for key, scene in saved["scenes"].items():
        rows = scene["rows"]
        assert list(rows) == ["network (noisy labels)", "GP", "S-BKI (best)", "S-CSM"]
        assert set(rows["network (noisy labels)"]) == {"held-out hits"}
        for name in ("GP", "S-BKI (best)", "S-CSM"):
            assert set(rows[name]) == set(demo.SCORED_SETS)
            for scored in rows[name].values():
                assert 0.0 <= scored["miou"] <= 1.0 and 0.0 <= scored["ece"] <= 1.0
                assert np.isfinite(scored["nll"])
                assert len(scored["iou"]) in (len(scene["classes"]), len(scene["classes"]) + 1)
        # S-BKI at its best: the support with the highest mIoU of each set
        for scored, ell in scene["bki_ell"].items():
            assert ell in demo.BKI_SUPPORTS
            by_ell = scene["s_bki"][f"S-BKI ell {ell:g}"][scored]
            assert by_ell == rows["S-BKI (best)"][scored]
            assert all(
                rows["S-BKI (best)"][scored]["miou"] >= r[scored]["miou"]
                for r in scene["s_bki"].values()
            )
        assert scene["cells"] > scene["seen_cells"] >= scene["surface_cells"] > 0
        assert scene["seconds"]["GP"] > 0
        assert (tmp_path / f"semantic_{key}.png").stat().st_size > 0
    table = (tmp_path / "table.md").read_text()
    assert table == metrics["_table"] and table.count("| GP |") == 2
    assert "S-BKI (best) (ell" in table


def test_the_scored_cells_of_a_scene(monkeypatch):
    """The seen cells are those the fit scans' beams reached: occupied ones near a hit, free
    ones a beam crossed; every cell of the grid is scored with its true category."""
    settings = dict(demo.SCENE_SETTINGS["floorplan"], spacing=4.0, beams=60)
    monkeypatch.setitem(demo.SCENE_SETTINGS, "floorplan", settings)
    scene = demo.floorplan_scene(0)
    test = demo.scene_test(scene)
    assert test.cells.shape == (int(np.prod(test.shape)), 2)
    assert np.all(test.y[test.surface] > 0) and np.all(test.surface <= test.seen)
    assert np.all(test.y[test.seen & ~test.surface] == 0)
    assert len(test.train) == len(scene.true) - len(scene.true) // demo.HOLD_OUT
    assert test.network.shape == (len(test.hits), len(scene.classes))
    assert test.hits_y.min() >= 0 and test.hits_y.max() < len(scene.classes)
    # a perfect map scores 1 where it is scored; the network's labels score below it
    perfect = np.eye(len(scene.classes) + 1)[test.y]
    exact = test.score(perfect, np.eye(len(scene.classes) + 1)[test.hits_y + 1])
    assert all(s["miou"] == 1.0 and s["accuracy"] == 1.0 for s in exact.values())
    assert test.score_network()["held-out hits"]["accuracy"] < 1.0
    seen_only = demo.scene_test(scene, every_cell=False)
    assert len(seen_only.cells) == int(test.seen.sum())
