"""Model files: a fitted model round-trips with its facts; other files and versions refused."""

from __future__ import annotations

import pickle
import re

import numpy as np
import pytest

from gpom.errors import GpomError, InputError
from gpom.io import model as model_io
from gpom.mapper import GPOccupancyMap
from scenes import room_scans

FAST = dict(quadrature_points=2, max_points=60, n_restarts=0, free_spacing=0.6, optimize=False)


def test_round_trip(tmp_path):
    m = GPOccupancyMap(**FAST).fit(room_scans(n_poses=2, n_beams=30))
    path = model_io.save_model(tmp_path / "model.pkl", m, {"resolution": 0.5})
    saved = model_io.load_model(path)
    assert saved.info == {"resolution": 0.5}
    pts = np.array([[0.0, 0.0], [3.2, 0.1]])
    np.testing.assert_array_equal(saved.model.predict_proba(pts), m.predict_proba(pts))
    with pytest.raises(InputError, match="not fitted"):
        model_io.save_model(tmp_path / "x.pkl", GPOccupancyMap())


def test_refuses_other_files_and_versions(tmp_path, monkeypatch):
    (tmp_path / "junk.pkl").write_bytes(b"junk")
    with pytest.raises(InputError, match="not a gpom model file"):
        model_io.load_model(tmp_path / "junk.pkl")
    (tmp_path / "dict.pkl").write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(InputError, match="not a gpom model file"):
        model_io.load_model(tmp_path / "dict.pkl")
    m = GPOccupancyMap(**FAST).fit(room_scans(n_poses=2, n_beams=30))
    path = model_io.save_model(tmp_path / "model.pkl", m)
    import gpom

    version = gpom.__version__
    monkeypatch.setattr(gpom, "__version__", "9.9.9")
    with pytest.raises(GpomError, match=rf"saved by gpom {re.escape(version)}, this is gpom 9.9.9"):
        model_io.load_model(path)
    assert model_io.load_model(path, check_version=False).gpom_version != "9.9.9"
    written = model_io.MODEL_FORMAT
    monkeypatch.setattr(model_io, "MODEL_FORMAT", written + 1)
    with pytest.raises(
        InputError, match=f"model file format {written}, this gpom reads {written + 1}"
    ):
        model_io.load_model(path, check_version=False)
    with pytest.raises(InputError, match="cannot read"):
        model_io.load_model(tmp_path / "missing.pkl")
