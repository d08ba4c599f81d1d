"""``gpom map --prior`` (continue a saved model with a new log) and ``gpom merge``."""

import json

import numpy as np
import pytest

from gpom.cli import main
from gpom.io.model import load_model
from tiny_logs import FAST_YAML, write_room_g2o


@pytest.fixture
def work(tmp_path, monkeypatch):
    (tmp_path / "fast.yaml").write_text(FAST_YAML)
    write_room_g2o(tmp_path / "a.g2o", n_poses=3)
    write_room_g2o(tmp_path / "b.g2o", n_poses=4, n_beams=50)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _map(log, out, *flags):
    rc = main(["-q", "map", log, "--config", "fast.yaml", "--out", out, "--save-model", *flags])
    assert rc == 0
    return load_model(f"{out}/model.gpom")


def test_map_with_a_prior_continues_the_saved_model(work):
    a = _map("a.g2o", "a")
    b = _map("b.g2o", "b", "--prior", "a/model.gpom")
    assert b.model.n_scans_ == 7 and len(b.model.training_) > len(a.model.training_)
    assert b.model.updates_["fitted_scans"] == 3 and b.model.updates_["updated_scans"] == 4
    assert b.model.updates_["hyperparameters"] == "as fitted"
    assert len(b.info["trajectory"]) == 7
    summary = json.loads((work / "b" / "summary.json").read_text())
    assert summary["model"]["updated_scans"] == 4
    # the prior's fit is kept: the same hyperparameters and PLSC
    assert b.model.classifier_.scale_ == a.model.classifier_.scale_
    # and the map is the saved model updated with the new log's scans
    again = load_model("a/model.gpom").model
    again.update(_scans("b.g2o"))
    X = np.random.default_rng(0).uniform(-3, 3, size=(200, 2))
    np.testing.assert_allclose(b.model.predict_proba(X), again.predict_proba(X), atol=1e-9)


def _scans(log):
    from gpom.io import read_log

    return read_log(log).scans


def test_merge_fuses_saved_models(work, capsys):
    a, b = _map("a.g2o", "a"), _map("b.g2o", "b")
    assert main(["merge", "a/model.gpom", "b/model.gpom", "--out", "both.gpom"]) == 0
    assert "both.gpom" in capsys.readouterr().out
    both = load_model("both.gpom")
    assert both.model.n_scans_ == 7 and both.model.updates_["merged_scans"] == 4
    assert both.info["merged_from"] == ["a/model.gpom", "b/model.gpom"]
    assert len(both.info["trajectory"]) == 7
    expect = a.model.merge(b.model)
    X = np.random.default_rng(1).uniform(-3, 3, size=(200, 2))
    np.testing.assert_array_equal(both.model.predict_proba(X), expect.predict_proba(X))
    assert main(["-q", "query", "both.gpom", "--out", "both-map", "--outputs", "npz"]) == 0
    assert (work / "both-map" / "map.npz").exists()


def test_merge_refuses_other_settings_and_one_model(work, capsys):
    _map("a.g2o", "a")
    _map("b.g2o", "b", "--tile-size", "3")
    assert main(["merge", "a/model.gpom", "b/model.gpom", "--out", "x.gpom"]) == 2
    assert "b/model.gpom: merge: the maps differ in tile_size" in capsys.readouterr().err
    assert main(["merge", "a/model.gpom", "--out", "x.gpom"]) == 2
    assert not (work / "x.gpom").exists()


def _as_pickle(src, dst):
    """The model file ``src`` as gpom wrote model files before they were data: a pickle."""
    import pickle

    from gpom import __version__

    saved = load_model(src)
    payload = {
        "magic": "gpom-model",
        "format": 2,
        "gpom_version": __version__,
        "model": saved.model,
        "info": saved.info,
    }
    with open(dst, "wb") as fh:
        pickle.dump(payload, fh, protocol=pickle.HIGHEST_PROTOCOL)
    return dst


def test_pickled_models_only_with_allow_pickle(work, capsys):
    a = _map("a.g2o", "a")
    _map("b.g2o", "b")
    _as_pickle("a/model.gpom", "a.pkl")
    _as_pickle("b/model.gpom", "b.pkl")
    capsys.readouterr()
    refused = [
        ["-q", "query", "a.pkl", "--out", "qa", "--outputs", "npz"],
        ["query", "a.pkl", "--points", "pts.csv", "--out", "p.csv"],
        [
            "-q",
            "map",
            "b.g2o",
            "--config",
            "fast.yaml",
            "--out",
            "c",
            "--prior",
            "a.pkl",
            "--save-model",
        ],
        ["merge", "a.pkl", "b.pkl", "--out", "both.gpom"],
    ]
    (work / "pts.csv").write_text("x,y\n0,0\n1,1\n")
    for argv in refused:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        last = err[-1]  # after a progress line
        assert last.startswith("gpom: error: ") and "Traceback" not in "".join(err), (argv, err)
        assert "a.pkl: a pickled model file" in last and "--allow-pickle" in last, err
    assert not (work / "c").exists() and not (work / "both.gpom").exists()
    for argv in refused:
        assert main([a for a in argv if a != "-q"] + ["--allow-pickle"]) == 0, argv
        err = capsys.readouterr().err
        assert "a.pkl: unpickling a model file runs code from the file" in err, (argv, err)
    from gpom.io.outputs import load_npz

    table = np.loadtxt(work / "p.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 2], a.model.predict_proba(table[:, :2]), atol=1e-12)
    assert load_npz(work / "qa" / "map.npz").probability.size > 0
    both = load_model("both.gpom")  # written as data
    assert both.model.n_scans_ == 7 and not both.pickled
    continued = load_model("c/model.gpom")
    assert continued.model.n_scans_ == 7
