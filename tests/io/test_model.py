"""Model files: data, not code. A fitted model round-trips bit for bit (predictions, grids,
updates); damaged, foreign and malformed files are refused with one line naming the file and
the key; pickles of earlier versions are read only when asked to."""

from __future__ import annotations

import copy
import io
import json
import logging
import os
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from gpom.core.mapper import GPOccupancyMap
from gpom.errors import GpomError, InputError
from gpom.io import model as model_io
from gpom.kernels import NeuralNetworkKernel, SquaredExponentialKernel
from scenes import cube_room_scans, room_scans

FAST = dict(quadrature_points=2, max_points=60, n_restarts=0, free_spacing=0.6, optimize=False)
INFO = {
    "resolution": 0.5,
    "bounds": [-3.0, -3.0, 3.0, 3.0],
    "trajectory": np.arange(6.0).reshape(3, 2),
    "position_covs": None,
    "config": {"model": {"tile_size": 2.0}, "thresholds": [0.3, 0.7]},
    "counts": {"scans": 3, "hits": np.int64(12)},
}


@pytest.fixture(scope="module")
def scans():
    return room_scans(n_poses=5, n_beams=40)


@pytest.fixture(scope="module")
def fitted(scans):
    """A map fitted on the first scans, hyperparameters learnt, the PLSC recalibrated."""
    params = dict(FAST, optimize=True, recalibrate=True, fit_points=60)
    return GPOccupancyMap(**params).fit(scans[:3])


@pytest.fixture
def saved(fitted, tmp_path):
    return model_io.save_model(tmp_path / "model.gpom", fitted, INFO)


def _assert_same_map(a, b, X, bounds, resolution):
    assert sorted(vars(a)) == sorted(vars(b))
    for x, y in zip(a.predict(X), b.predict(X), strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.predict_proba(X), b.predict_proba(X))
    ga, gb = a.grid(bounds, resolution), b.grid(bounds, resolution)
    for name in ("probability", "variance", "mean", "classes"):
        np.testing.assert_array_equal(getattr(ga, name), getattr(gb, name))


def test_round_trip_bit_for_bit_and_updates_as_the_saved_model(fitted, saved, scans):
    loaded = model_io.load_model(saved)
    assert not loaded.pickled
    model = loaded.model
    assert model.state_._gps == {} and model.classifier_.recalibrate
    assert not np.array_equal(model.classifier_.beta_, [1.0, 1.0, 0.0])  # a recalibration
    X = np.random.default_rng(0).uniform(-4, 4, size=(400, 2))
    _assert_same_map(fitted, model, X, (-3.0, -3.0, 3.0, 3.0), 0.25)
    # info: arrays stay arrays, the rest plain JSON
    assert set(loaded.info) == set(INFO)
    np.testing.assert_array_equal(loaded.info["trajectory"], INFO["trajectory"])
    assert loaded.info["trajectory"].dtype == np.float64
    assert loaded.info["counts"] == {"scans": 3, "hits": 12}
    assert loaded.info["config"] == INFO["config"] and loaded.info["position_covs"] is None
    # an update after loading is the update of the model that was saved
    again = copy.deepcopy(fitted).update(scans[3:])
    model.update(scans[3:])
    _assert_same_map(again, model, X, (-3.0, -3.0, 3.0, 3.0), 0.25)
    # an updated (and refreshed) model round-trips too
    model.refresh()
    grown = model_io.load_model(model_io.save_model(saved.with_name("grown.gpom"), model)).model
    assert grown.updates_["refreshed_at"] == [5] and grown.heading_warned_ is False
    assert grown.updates_ == model.updates_ and grown.n_scans_ == 5
    _assert_same_map(model, grown, X, (-3.0, -3.0, 3.0, 3.0), 0.25)
    # and saving the loaded model gives the same file
    first = model_io.model_bytes(fitted, INFO)
    assert model_io.model_bytes(model_io.load_model(saved).model, INFO) == first


def test_round_trip_3d_with_a_squared_exponential_kernel(tmp_path):
    scans = cube_room_scans(n_poses=3)
    kernel = SquaredExponentialKernel(lengthscale=np.array([0.4, 0.5, 0.6]))
    m = GPOccupancyMap(
        kernel,
        **dict(FAST, optimize=True, fit_points=60),
        merge_resolution=0.1,
        free_merge_resolution=0.2,
    ).fit(scans[:2])
    path = model_io.save_model(tmp_path / "room.gpom", m)
    loaded = model_io.load_model(path).model
    assert type(loaded.kernel_) is SquaredExponentialKernel
    assert isinstance(loaded.kernel_.lengthscale, np.ndarray)
    assert loaded._lattice() == (0.1, 0.2) and loaded.state_.merge_resolution == (0.1, 0.2)
    X = np.random.default_rng(1).uniform([-2, -2, 0], [2, 2, 2.5], size=(300, 3))
    _assert_same_map(m, loaded, X, (-2.0, -2.0, 0.0, 2.0, 2.0, 2.5), 0.5)
    m.update(scans[2:])
    loaded.update(scans[2:])
    _assert_same_map(m, loaded, X, (-2.0, -2.0, 0.0, 2.0, 2.0, 2.5), 0.5)


def test_the_file_is_a_zip_of_json_and_plain_arrays(saved):
    with zipfile.ZipFile(saved) as zf:
        doc = json.loads(zf.read("model.json"))
        names = zf.namelist()
        for name in names:
            if name.endswith(".npy"):  # every array loads without pickle
                np.lib.format.read_array(io.BytesIO(zf.read(name)), allow_pickle=False)
    assert doc["format"] == model_io.MODEL_FORMAT and doc["magic"] == "gpom-model"
    assert doc["fitted"]["kernel_"]["type"] == "NeuralNetworkKernel"
    assert doc["fitted"]["kernel_"]["params"]["bias_bounds"] == "fixed"
    assert {"arrays/mean.npy", "arrays/cov.npy", "arrays/info.trajectory.npy"} <= set(names)
    assert doc["info_arrays"] == ["trajectory"]


def test_save_refuses_unfitted_models_and_unknown_kernels(tmp_path, fitted):
    with pytest.raises(InputError, match="not fitted"):
        model_io.save_model(tmp_path / "x.gpom", GPOccupancyMap())

    class MyKernel(NeuralNetworkKernel):
        pass

    other = copy.copy(fitted)
    other.kernel_ = MyKernel()
    with pytest.raises(InputError, match="kernel MyKernel is not one of gpom's"):
        model_io.save_model(tmp_path / "x.gpom", other)
    assert not (tmp_path / "x.gpom").exists()


# -- refusals ------------------------------------------------------------------------------------
def _rewrite(src, dst, doc=None, arrays=None, drop=()):
    """A copy of the model file ``src`` at ``dst`` with ``doc`` changed by a function and
    ``arrays`` replaced."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            if name in drop:
                continue
            data = zin.read(name)
            if name == "model.json" and doc is not None:
                d = json.loads(data)
                doc(d)
                data = json.dumps(d).encode()
            key = name.removeprefix("arrays/").removesuffix(".npy")
            if arrays and key in arrays:
                buf = io.BytesIO()
                np.lib.format.write_array(buf, arrays[key], allow_pickle=True)
                data = buf.getvalue()
            zout.writestr(name, data)
    return dst


def _refused(path, pattern, error=InputError):
    with pytest.raises(error) as caught:
        model_io.load_model(path)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    assert re.search(pattern, message), message


def test_the_format_version_decides_not_the_gpom_version(saved, tmp_path, monkeypatch):
    def future(d):
        d["format"] = 99

    newer = _rewrite(saved, tmp_path / "v.gpom", future)
    _refused(newer, "model file format 99, this gpom reads 3")
    import gpom.version

    version = gpom.version.__version__
    monkeypatch.setattr(gpom.version, "__version__", "9.9.9")
    # a model file is data: another gpom of the same format reads it (robots on two releases)
    assert model_io.load_model(saved).gpom_version == version
    with pytest.raises(GpomError, match=rf"saved by gpom {re.escape(version)}, this is gpom"):
        model_io.load_model(saved, check_version=True)


def test_refuses_damaged_truncated_and_foreign_files(saved, tmp_path):
    raw = saved.read_bytes()
    cases = {
        "truncated": (raw[: len(raw) // 2], "damaged or truncated model file"),
        "empty": (b"", "not a gpom model file"),
        "junk": (b"junk", "not a gpom model file"),
        "npz": (None, r"not a gpom model file \(no model.json\)"),
        "other json": (None, "not a gpom model file \\(model.json is not gpom's\\)"),
        "bad json": (None, "damaged model file \\(model.json"),
    }
    buf = io.BytesIO()
    np.savez(buf, a=np.zeros(3))
    files = {"npz": buf.getvalue()}
    for name, text in (("other json", b'{"format": 3}'), ("bad json", b'{"magic": ')):
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr("model.json", text)
        files[name] = buf.getvalue()
    for name, (data, pattern) in cases.items():
        path = tmp_path / f"{name.replace(' ', '-')}.gpom"
        path.write_bytes(files[name] if data is None else data)
        _refused(path, pattern)
    # a flipped byte inside an array: its checksum (or the deflate stream) fails
    with zipfile.ZipFile(saved) as zf:
        info = zf.getinfo("arrays/cov.npy")
    at = info.header_offset + 30 + len(info.filename) + info.compress_size // 2
    broken = bytearray(raw)
    broken[at] ^= 0xFF
    (tmp_path / "flipped.gpom").write_bytes(bytes(broken))
    _refused(tmp_path / "flipped.gpom", "array 'cov': unreadable")
    _refused(tmp_path / "missing.gpom", "cannot read the model file")


@pytest.mark.parametrize(
    ("key", "pattern"),
    [
        ("fitted.noise_", "model.json: 'fitted.noise_': missing"),
        ("params.tile_size", "model.json: 'params.tile_size': missing"),
        ("state.seed", "model.json: 'state.seed': missing"),
        ("fitted.classifier_.offset_", "'fitted.classifier_.offset_': missing"),
        ("fitted.kernel_.params.bias_bounds", "'fitted.kernel_.params.bias_bounds': missing"),
        ("info", "'info': missing"),
    ],
)
def test_refuses_a_document_with_missing_keys(saved, tmp_path, key, pattern):
    def drop(d):
        *parents, last = key.split(".")
        for part in parents:
            d = d[part]
        del d[last]

    _refused(_rewrite(saved, tmp_path / "k.gpom", drop), pattern)


def test_refuses_wrong_values_and_unknown_kernels(saved, tmp_path):
    def setter(key, value):
        def change(d):
            *parents, last = key.split(".")
            for part in parents:
                d = d[part]
            d[last] = value

        return change

    cases = [
        ("fitted.kernel_.type", "os.system", "'fitted.kernel_.type': unknown kernel 'os.system'"),
        ("fitted.noise_", "0.3", "'fitted.noise_': expected a number, got '0.3'"),
        ("state.n", 1.5, "'state.n': expected an int, got 1.5"),
        ("params.extra", 1, "'params.extra': unknown key"),
        ("params.tile_size", -1.0, "'params': tile_size: must be > 0"),
        ("fitted.classifier_.beta_", [1, 2], "'fitted.classifier_.beta_': expected 3 numbers"),
    ]
    for k, (key, value, pattern) in enumerate(cases):
        _refused(_rewrite(saved, tmp_path / f"w{k}.gpom", setter(key, value)), pattern)


def test_refuses_arrays_of_the_wrong_shape_or_dtype(saved, fitted, tmp_path):
    n = len(fitted.training_)
    cases = {
        "mean": (np.zeros((n, 3)), rf"array 'mean': expected float64 of shape \[{n}, 2\], got "),
        "key": (np.zeros(n), rf"array 'key': expected int64 of shape \[{n}\], got float64"),
        "y": (np.zeros(n, dtype=np.float32), "array 'y': expected float64 .* got float32"),
        "cov": (np.array([object()] * 2), r"array 'cov': unreadable \(Object arrays"),
    }
    for name, (array, pattern) in cases.items():
        _refused(_rewrite(saved, tmp_path / f"{name}.gpom", arrays={name: array}), pattern)
    _refused(
        _rewrite(saved, tmp_path / "gone.gpom", drop=("arrays/weight.npy",)),
        "array 'weight': missing",
    )


# -- pickles of earlier versions -----------------------------------------------------------------
def _old_pickle(path, model, info=None, fmt=2):
    """A model file as gpom wrote them before format 3: a pickle."""
    from gpom import __version__

    payload = {
        "magic": "gpom-model",
        "format": fmt,
        "gpom_version": __version__,
        "model": model,
        "info": info or {},
    }
    path.write_bytes(pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL))
    return path


class _Payload:
    """A pickle that runs code when loaded: makes a folder."""

    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (os.mkdir, (str(self.target),))


def test_pickles_only_with_allow_pickle_and_a_warning(fitted, tmp_path, caplog):
    # found by its first byte, whatever its name
    old = _old_pickle(tmp_path / "model.gpom", fitted, {"resolution": 0.5})
    _refused(old, "a pickled model file .*unpickling runs code .*--allow-pickle")
    with caplog.at_level(logging.WARNING, logger="gpom.io.model"):
        saved = model_io.load_model(old, allow_pickle=True)
    assert saved.pickled and saved.info == {"resolution": 0.5}
    assert "unpickling a model file runs code from the file" in caplog.text
    X = np.random.default_rng(2).uniform(-4, 4, size=(100, 2))
    np.testing.assert_array_equal(saved.model.predict_proba(X), fitted.predict_proba(X))
    # saved again, it is data
    again = model_io.save_model(tmp_path / "new.gpom", saved.model, saved.info)
    np.testing.assert_array_equal(
        model_io.load_model(again).model.predict_proba(X), fitted.predict_proba(X)
    )
    with pytest.raises(InputError, match="pickled model file format 1, this gpom reads 2"):
        model_io.load_model(_old_pickle(tmp_path / "v1.pkl", fitted, fmt=1), allow_pickle=True)


def test_a_pickle_is_never_unpickled_without_the_flag(tmp_path):
    target = tmp_path / "ran"
    path = tmp_path / "evil.gpom"
    path.write_bytes(pickle.dumps(_Payload(target)))
    _refused(path, "--allow-pickle")
    assert not target.exists()
    with pytest.raises(InputError, match="not a gpom model file"):
        model_io.load_model(path, allow_pickle=True)  # what the flag means: it ran
    assert target.exists()


def test_a_pickle_of_the_flat_layout_loads_where_its_classes_live_now():
    """``data/model-0.1.0.pkl`` was pickled by gpom 0.1.0 before its layers: it names
    ``gpom.mapper.GPOccupancyMap``, ``gpom.map_state.MapState``, ``gpom.tiling.Tiling`` and
    so on. Read with ``allow_pickle``, it predicts what it predicted then (saved beside it),
    to rounding."""
    from gpom.io.legacy import MOVED_MODULES

    data = Path(__file__).parent / "data"
    path = data / "model-0.1.0.pkl"
    assert b"gpom.mapper" in path.read_bytes() and "gpom.mapper" in MOVED_MODULES
    _refused(path, "a pickled model file .*--allow-pickle")
    saved = model_io.load_model(path, allow_pickle=True)
    assert saved.pickled and type(saved.model) is GPOccupancyMap
    X = np.array([[0.3, -0.4], [1.0, 1.2], [-2.0, 0.5]])
    # to rounding: another numpy / BLAS build sums the same products in another order
    np.testing.assert_allclose(
        np.stack(saved.model.predict(X)),
        np.load(data / "model-0.1.0-predictions.npy"),
        rtol=1e-12,
        atol=0,
    )


def test_the_variance_floor_is_kept_and_a_file_without_it_still_loads(saved, tmp_path):
    fitted = model_io.load_model(saved).model
    assert fitted.variance_floor_ > 0

    def older(d):
        del d["fitted"]["variance_floor_"]

    path = _rewrite(saved, tmp_path / "older.gpom", older)
    model = model_io.load_model(path).model
    assert not hasattr(model, "variance_floor_")  # classes by the thresholds alone
    X = np.array([[30.0, 30.0], [0.0, 0.0]])
    mean, var = model.predict(X)
    from gpom.core.classifier import classify

    expected = classify(model.proba_from_latent(mean, var), 0.3, 0.7)
    np.testing.assert_array_equal(model.classify(X), expected)


def test_a_file_without_a_later_parameter_takes_its_default(saved, tmp_path):
    def older(d):
        del d["params"]["free_far"]

    model = model_io.load_model(_rewrite(saved, tmp_path / "older.gpom", older)).model
    assert model.free_far is None

    def unknown(d):
        d["params"]["no_such_parameter"] = 1

    _refused(_rewrite(saved, tmp_path / "unknown.gpom", unknown), "params.no_such_parameter")


# -- semantic maps ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def semantic():
    """A semantic map of two walls of two classes (its occupancy map fitted with it)."""
    from core.test_semantic import two_walls
    from gpom.core.semantic import SemanticGPMap

    scans = two_walls(n_poses=8)
    return SemanticGPMap(GPOccupancyMap(**FAST)).fit(scans[:6]), scans


def _assert_same_semantic(a, b, X):
    assert sorted(vars(a)) == sorted(vars(b))
    for x, y in zip(a.predict_distribution(X), b.predict_distribution(X), strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(a.predict_class_latent(X), b.predict_class_latent(X), strict=True):
        np.testing.assert_array_equal(x, y)


def test_a_semantic_map_round_trips_bit_for_bit_and_grows_as_the_saved_one(semantic, tmp_path):
    sem, scans = semantic
    path = model_io.save_model(tmp_path / "sem.gpom", sem.occupancy_, INFO, semantic=sem)
    loaded = model_io.load_model(path)
    assert loaded.semantic.occupancy_ is loaded.model and loaded.semantic.occupancy is loaded.model
    X = np.vstack([np.random.default_rng(4).uniform(-4, 4, size=(300, 2)), [[3.0, 0.0]]])
    _assert_same_semantic(sem, loaded.semantic, X)
    np.testing.assert_array_equal(loaded.semantic.classes_, sem.classes_)
    assert loaded.semantic.calibration_ == sem.calibration_ == "held-out"
    # saved again: the same bytes
    again = model_io.model_bytes(loaded.model, INFO, loaded.semantic)
    assert again == model_io.model_bytes(sem.occupancy_, INFO, sem)
    # an update after loading is the update of the map that was saved
    grown = copy.deepcopy(sem).update(scans[6:])
    loaded.semantic.update(scans[6:])
    _assert_same_semantic(grown, loaded.semantic, X)
    with zipfile.ZipFile(path) as zf:
        doc = json.loads(zf.read("model.json"))
        names = set(zf.namelist())
    assert doc["format"] == model_io.MODEL_FORMAT and doc["semantic"]["n_classes"] == 2
    assert {"arrays/semantic.labels.npy", "arrays/semantic.classes_.npy"} <= names


def test_a_3d_semantic_map_round_trips(tmp_path):
    from core.test_semantic import two_walls_3d
    from gpom.core.semantic import SemanticGPMap

    sem = SemanticGPMap(GPOccupancyMap(**FAST)).fit(two_walls_3d())
    loaded = model_io.load_model(
        model_io.save_model(tmp_path / "s3.gpom", sem.occupancy_, None, sem)
    )
    X = np.random.default_rng(5).uniform([-4, -1, 0], [4, 1, 2], size=(200, 3))
    _assert_same_semantic(sem, loaded.semantic, X)


def test_an_occupancy_file_has_no_semantic_part(saved, semantic, tmp_path):
    assert model_io.load_model(saved).semantic is None
    with zipfile.ZipFile(saved) as zf:
        assert "semantic" not in json.loads(zf.read("model.json"))
    sem, scans = semantic
    other = GPOccupancyMap(**FAST).fit(scans[:3])
    with pytest.raises(InputError, match="not fitted on this occupancy map"):
        model_io.save_model(tmp_path / "x.gpom", other, None, semantic=sem)
    assert not (tmp_path / "x.gpom").exists()


def test_refuses_a_damaged_semantic_part(semantic, tmp_path):
    sem, _ = semantic
    path = model_io.save_model(tmp_path / "sem.gpom", sem.occupancy_, None, semantic=sem)

    def drop(d):
        del d["semantic"]["fitted"]["gamma_"]

    def unknown(d):
        d["semantic"]["params"]["no_such"] = 1

    _refused(_rewrite(path, tmp_path / "a.gpom", drop), "'semantic.fitted.gamma_': missing")
    _refused(_rewrite(path, tmp_path / "b.gpom", unknown), "'semantic.params.no_such': unknown")
    n = len(sem.hits_)
    _refused(
        _rewrite(path, tmp_path / "c.gpom", arrays={"semantic.labels": np.zeros((n, 3))}),
        rf"array 'semantic.labels': expected float64 of shape \[{n}, 2\]",
    )
    _refused(
        _rewrite(path, tmp_path / "d.gpom", drop=("arrays/semantic.key.npy",)),
        "array 'semantic.key': missing",
    )
