"""Fitted models on disk: :func:`save_model` / :func:`load_model` (``gpom map --save-model``,
``gpom query MODEL``, ``gpom map --prior MODEL``, ``gpom merge``).

A model file (``model.gpom``) is data, safe to share: a zip holding one JSON document,
``model.json``, and plain numeric arrays, ``arrays/NAME.npy``, read with ``allow_pickle=False``.
The document holds the format version, the gpom version that wrote it, the estimator's
constructor parameters, what the fit learnt (the kernel, named from :data:`KERNELS`, with its
hyperparameters and bounds; the noise; the quadrature rule; the PLSC; ``calibration_``,
``variance_floor_`` (optional: files written before it lack it),
``updates_``, ``n_scans_``), the map state's settings (tiling, margin, merge lattice, seed) and
the run's ``info`` (trajectory, bounds, resolution, configuration). The arrays are the training
points of the map state (``mean``, ``cov``, ``y``, ``scan``, ``weight`` and the merge ``key`` of
each), the lattice corners and the arrays of ``info``. Loading builds the objects from these
(:meth:`~gpom.core.map_state.MapState.restore`: the tile cache empty): the loaded model predicts
and updates exactly as the saved one; nothing in a file chooses what code runs. Loading refuses
another format version and, by default, another gpom version (a release may change what a
model computes: refit rather than trust an old file).

A semantic map (:class:`~gpom.core.semantic.SemanticGPMap` on the file's occupancy map) adds
the part ``semantic`` to the document (its constructor parameters but the occupancy map, the
class GP's kernel and noise, the link's ``beta_`` and ``gamma_``, ``calibration_``,
``n_scans_``) and the arrays ``semantic.classes_``, ``semantic.prior_``,
``semantic.confusion_`` and its merged hits (``semantic.mean``, ``semantic.cov``,
``semantic.labels``, ``semantic.weight``, ``semantic.key``, ``semantic.scan``): loaded, it is
:attr:`SavedModel.semantic`, predicting and growing as the saved one. The part is optional
within the format: a file without it (an occupancy map, or a file of a gpom before semantic
maps) loads with ``semantic`` None, and a gpom before it reads a semantic file's occupancy map
alone.

Model files of earlier gpom versions (pickles, ``model.pkl``) are read only with
``allow_pickle=True`` (``--allow-pickle``): unpickling runs code chosen by whoever wrote the
file, so load those only from sources you trust.
"""

from __future__ import annotations

import dataclasses
import inspect
import io
import json
import logging
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from gpom.errors import GpomError, InputError
from gpom.io.legacy import legacy_loads
from gpom.kernels import NeuralNetworkKernel, SquaredExponentialKernel
from gpom.utils.files import atomic_open

__all__ = ["KERNELS", "MODEL_FORMAT", "SavedModel", "load_model", "model_bytes", "save_model"]

log = logging.getLogger(__name__)

MODEL_FORMAT = 3
"""Version of the model file layout; bumped when it changes (3: a zip of JSON and arrays;
2: a pickle of the estimator with its map state)."""

_PICKLE_FORMAT = 2  # the last pickled layout, read with allow_pickle=True
_MAGIC = "gpom-model"
_DOCUMENT = "model.json"
_ARRAY_DIR = "arrays/"

#: The kernels a model file may name (``kernel.type``): the only classes it can make.
KERNELS: dict[str, type] = {k.__name__: k for k in (NeuralNetworkKernel, SquaredExponentialKernel)}


@dataclass
class SavedModel:
    """A model file's content: the fitted ``model``, the ``gpom_version`` that wrote it and
    ``info`` (e.g. ``trajectory [N, 2]``, ``bounds``, ``resolution``, ``config``); ``pickled``:
    read from a pickle (``allow_pickle=True``); ``semantic``: the semantic map on ``model``
    (a :class:`~gpom.core.semantic.SemanticGPMap` whose ``occupancy_`` is ``model``), or None."""

    model: Any
    gpom_version: str
    info: dict = field(default_factory=dict)
    pickled: bool = False
    semantic: Any = None


# -- writing -------------------------------------------------------------------------------------
def model_bytes(model: Any, info: dict | None = None, semantic: Any = None) -> bytes:
    """The bytes of a model file for ``model`` (fitted), ``info`` and ``semantic``."""
    buffer = io.BytesIO()
    _write(buffer, model, info, semantic)
    return buffer.getvalue()


def save_model(
    path: str | Path, model: Any, info: dict | None = None, semantic: Any = None
) -> Path:
    """Write a fitted model (and ``info``; with ``semantic``, the fitted
    :class:`~gpom.core.semantic.SemanticGPMap` on ``model``) to ``path``, atomically."""
    if not hasattr(model, "classifier_"):  # before the file is opened
        raise InputError("save_model: the model is not fitted")
    if semantic is not None and getattr(semantic, "occupancy_", None) is not model:
        raise InputError("save_model: the semantic map is not fitted on this occupancy map")
    with atomic_open(path) as fh:
        _write(fh, model, info, semantic)
    return Path(path)


def _write(fh: BinaryIO, model: Any, info: dict | None, semantic: Any = None) -> None:
    doc, arrays = _document(model, dict(info or {}))
    if semantic is not None:
        doc["semantic"], parts = _semantic_document(semantic)
        arrays.update({f"semantic.{k}": v for k, v in parts.items()})
    text = json.dumps(doc, default=_plain, indent=1)
    with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        # no time stamp (1980-01-01): the same model and info make the same bytes
        zf.writestr(zipfile.ZipInfo(_DOCUMENT), text, zipfile.ZIP_DEFLATED, 1)
        for name, array in arrays.items():
            with zf.open(f"{_ARRAY_DIR}{name}.npy", "w", force_zip64=True) as out:
                np.lib.format.write_array(out, np.ascontiguousarray(array), allow_pickle=False)


def _plain(value: Any) -> Any:
    """JSON for the numpy values and paths of ``info`` (``json.dumps``'s ``default``)."""
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"save_model: cannot write a {type(value).__name__} ({value!r})")


def _document(model: Any, info: dict) -> tuple[dict, dict[str, np.ndarray]]:
    """The JSON document and the arrays of a fitted model file."""
    from gpom.core.classifier import PLSC
    from gpom.core.mapper import GPOccupancyMap
    from gpom.version import __version__

    if type(model) is not GPOccupancyMap:
        raise InputError(f"save_model: a {type(model).__name__}, not a GPOccupancyMap")
    if not hasattr(model, "classifier_"):
        raise InputError("save_model: the model is not fitted")
    params = {}
    for name in _init_names(GPOccupancyMap):
        if not hasattr(model, name):
            raise InputError(f"save_model: the model has no {name!r} (an older gpom's: refit)")
        value = getattr(model, name)
        params[name] = _kernel_doc(value) if name == "kernel" and value is not None else value
    plsc = model.classifier_
    if type(plsc) is not PLSC:
        raise InputError(f"save_model: classifier_ is a {type(plsc).__name__}, not a PLSC")
    beta = getattr(plsc, "beta_", None)
    state = model.state_
    training = state.training
    n = len(training)
    doc = {
        "magic": _MAGIC,
        "format": MODEL_FORMAT,
        "gpom_version": __version__,
        "estimator": "GPOccupancyMap",
        "dim": int(training.mean.shape[1]),
        "params": params,
        "fitted": {
            "kernel_": _kernel_doc(model.kernel_),
            "noise_": model.noise_,
            "log_marginal_likelihood_": model.log_marginal_likelihood_,
            "quadrature_": dataclasses.asdict(model.quadrature_),
            "classifier_": {
                "params": {k: getattr(plsc, k) for k in _init_names(PLSC)},
                "offset_": plsc.offset_,
                "scale_": plsc.scale_,
                "beta_": None if beta is None else np.asarray(beta, dtype=float),
            },
            "calibration_": model.calibration_,
            "updates_": model.updates_,
            "n_scans_": int(model.n_scans_),
            "fit_regions_": getattr(model, "fit_regions_", None),
            "heading_warned_": getattr(model, "heading_warned_", None),
            "variance_floor_": getattr(model, "variance_floor_", None),
        },
        "state": {
            "n": n,
            "tile_size": float(state.tiling.size),
            "margin": state.margin,
            "merge_resolution": state.merge_resolution,
            "seed": state.seed,
            "cache": state.cache,
            "tolerance": state.tolerance,
            "counts": state.counts,
        },
        "info": {k: v for k, v in info.items() if not isinstance(v, np.ndarray)},
        "info_arrays": sorted(k for k, v in info.items() if isinstance(v, np.ndarray)),
    }
    arrays = {
        "anchor_": model.anchor_,
        "tiling_origin": state.tiling.origin,
        "state_anchor": state.anchor,
        "mean": training.mean,
        "cov": training.cov,
        "y": training.y,
        "scan": training.scan,
        "weight": training.weight,
        "key": state.keys,
    }
    for key in doc["info_arrays"]:
        if info[key].dtype.kind not in "biuf":
            raise InputError(f"save_model: info[{key!r}] is not numeric ({info[key].dtype})")
        arrays[f"info.{key}"] = info[key]
    return doc, arrays


def _semantic_document(semantic: Any) -> tuple[dict, dict[str, np.ndarray]]:
    """The ``semantic`` part of the document and its arrays (their names less ``semantic.``)."""
    from gpom.core.semantic import SemanticGPMap

    if type(semantic) is not SemanticGPMap:
        raise InputError(f"save_model: a {type(semantic).__name__}, not a SemanticGPMap")
    if not hasattr(semantic, "field_"):
        raise InputError("save_model: the semantic map is not fitted")
    params = {}
    for name in _init_names(SemanticGPMap):
        if name == "occupancy":  # the file's occupancy map
            continue
        value = getattr(semantic, name)
        params[name] = _kernel_doc(value) if name == "kernel" and value is not None else value
    hits = semantic.hits_
    doc = {
        "estimator": "SemanticGPMap",
        "n": len(hits),
        "n_classes": int(semantic.n_classes_),
        "params": params,
        "fitted": {
            "kernel_": _kernel_doc(semantic.kernel_),
            "noise_": float(semantic.noise_),
            "log_marginal_likelihood_": semantic.log_marginal_likelihood_,
            "beta_": float(semantic.beta_),
            "gamma_": float(semantic.gamma_),
            "calibration_": semantic.calibration_,
            "n_scans_": int(semantic.n_scans_),
        },
    }
    arrays = {
        "classes_": np.asarray(semantic.classes_, dtype=np.int64),
        "prior_": semantic.prior_,
        "confusion_": semantic.confusion_,
        "mean": hits.mean,
        "cov": hits.cov,
        "labels": hits.labels,
        "weight": hits.weight,
        "key": hits.key,
        "scan": hits.scan,
    }
    return doc, arrays


def _kernel_doc(kernel: Any) -> dict:
    """``{"type": NAME, "params": values and bounds}`` of one of :data:`KERNELS`."""
    name = type(kernel).__name__
    if KERNELS.get(name) is not type(kernel):
        raise InputError(
            f"save_model: kernel {name} is not one of gpom's ({', '.join(KERNELS)}): "
            "a model file names its kernel from that list"
        )
    params = kernel.get_params()
    extra = sorted(set(vars(kernel)) - set(params))
    if extra:
        raise InputError(f"save_model: kernel {name} holds more than its parameters: {extra}")
    return {"type": name, "params": params}


def _init_names(cls: type) -> list[str]:
    return [p for p in inspect.signature(cls.__init__).parameters if p != "self"]


# -- reading -------------------------------------------------------------------------------------
def load_model(
    path: str | Path, check_version: bool = False, allow_pickle: bool = False
) -> SavedModel:
    """Read a model file written by :func:`save_model`.

    Parameters
    ----------
    path : the file.
    check_version : also refuse a file written by another gpom version (by default the
        file's format version decides: a model file is data, read by any gpom of its format).
        A pickle from another gpom version is always refused: its attributes may differ.
    allow_pickle : also read the pickled model files of earlier gpom versions. Unpickling runs
        code chosen by whoever wrote the file: only for files you trust (a warning is logged).
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(4)
            if head[:1] == b"\x80":  # a pickle's protocol byte, whatever the file's name
                if not allow_pickle:
                    raise InputError(
                        f"{path}: a pickled model file (an earlier gpom's): unpickling runs "
                        "code from the file; if you trust it, pass --allow-pickle "
                        "(load_model(..., allow_pickle=True)), or refit"
                    )
                log.warning(
                    "%s: unpickling a model file runs code from the file: trusted files only",
                    path,
                )
                return _load_pickle(path, head + fh.read())
            try:
                zf = zipfile.ZipFile(fh)
            except zipfile.BadZipFile:
                if head[:2] == b"PK":
                    raise InputError(
                        f"{path}: damaged or truncated model file (not a readable zip)"
                    ) from None
                raise InputError(f"{path}: not a gpom model file") from None
            with zf:
                return _Reader(path, zf).model(check_version)
    except OSError as exc:
        raise InputError(f"{path}: cannot read the model file ({exc.strerror or exc})") from None


class _Reader:
    """Checked access to a model file's document and arrays; every error names the file and
    the key at fault."""

    def __init__(self, path: Path, zf: zipfile.ZipFile) -> None:
        self.path, self.zf = path, zf
        try:
            text = zf.read(_DOCUMENT)
        except KeyError:
            raise InputError(f"{path}: not a gpom model file (no {_DOCUMENT})") from None
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as exc:
            raise InputError(f"{path}: damaged model file ({_DOCUMENT}: {exc})") from None
        try:
            self.doc = json.loads(text)
        except (ValueError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: damaged model file ({_DOCUMENT}: {exc})") from None
        if not isinstance(self.doc, dict) or self.doc.get("magic") != _MAGIC:
            raise InputError(f"{path}: not a gpom model file ({_DOCUMENT} is not gpom's)")

    def fail(self, key: str, what: str) -> InputError:
        return InputError(f"{self.path}: {_DOCUMENT}: {key!r}: {what}")

    def get(self, key: str, kind: str = "any") -> Any:
        """The value at the dotted ``key``, checked to be of ``kind``: ``number``, ``int``,
        ``str``, ``bool``, ``dict``, ``list``, or ``any``; ``?`` after it allows null."""
        value: Any = self.doc
        for part in key.split("."):
            if not isinstance(value, dict) or part not in value:
                raise self.fail(key, "missing")
            value = value[part]
        optional, kind = kind.endswith("?"), kind.rstrip("?")
        if value is None and optional:
            return None
        if not _is(value, kind):
            raise self.fail(key, f"expected {'a' if kind != 'int' else 'an'} {kind}, got {value!r}")
        return value

    def keys(self, key: str, expected: list[str], optional: tuple[str, ...] = ()) -> dict:
        """The dict at ``key``, holding exactly the keys ``expected`` (and any of
        ``optional``: keys a later gpom added to the same format)."""
        found = self.get(key, "dict")
        for name in expected:
            if name not in found:
                raise self.fail(f"{key}.{name}", "missing")
        unknown = sorted(set(found) - set(expected) - set(optional))
        if unknown:
            raise self.fail(f"{key}.{unknown[0]}", "unknown key")
        return found

    def array(self, name: str, kind: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        """The array ``name``: of dtype kind ``kind`` (``f`` float64, ``i`` int64, ``n`` any
        numeric) and ``shape``."""
        member = f"{_ARRAY_DIR}{name}.npy"
        try:
            with self.zf.open(member) as fh:
                array = np.lib.format.read_array(fh, allow_pickle=False)
        except KeyError:
            raise InputError(f"{self.path}: array {name!r}: missing") from None
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
            raise InputError(f"{self.path}: array {name!r}: unreadable ({exc})") from None
        dtypes = {"f": (np.dtype(np.float64),), "i": (np.dtype(np.int64),)}
        ok = array.dtype.kind in "biuf" if kind == "n" else array.dtype in dtypes[kind]
        if not ok or (shape is not None and array.shape != shape):
            want = {"f": "float64", "i": "int64", "n": "numeric"}[kind]
            raise InputError(
                f"{self.path}: array {name!r}: expected {want} of shape "
                f"{list(shape) if shape is not None else 'any'}, got {array.dtype} "
                f"{list(array.shape)}"
            )
        return array

    def model(self, check_version: bool) -> SavedModel:
        from gpom.core.classifier import PLSC
        from gpom.core.map_state import MapState
        from gpom.core.mapper import GPOccupancyMap
        from gpom.core.tiling import Tiling
        from gpom.core.training import TrainingSet
        from gpom.kernels import GaussHermite
        from gpom.version import __version__

        written = self.doc.get("format")
        if written != MODEL_FORMAT:
            raise InputError(
                f"{self.path}: model file format {written}, this gpom reads {MODEL_FORMAT}"
            )
        version = self.get("gpom_version", "str")
        if check_version and version != __version__:
            raise GpomError(
                f"{self.path}: saved by gpom {version}, this is gpom {__version__}: refit the "
                "map (gpom map ... --save-model)"
            )
        if self.get("estimator", "str") != "GPOccupancyMap":
            raise self.fail("estimator", f"unknown estimator {self.doc['estimator']!r}")
        dim = self.get("dim", "int")
        if dim not in (2, 3):
            raise self.fail("dim", f"expected 2 or 3, got {dim}")
        names = [n for n in _init_names(GPOccupancyMap) if n not in _LATER_PARAMS]
        params = {**_LATER_PARAMS, **self.keys("params", names, optional=tuple(_LATER_PARAMS))}
        for name, value in params.items():
            params[name] = _tuples(value)
        if params["kernel"] is not None:
            params["kernel"] = self.kernel("params.kernel")
        model = GPOccupancyMap(**params)
        try:
            model._check_params()
        except (InputError, TypeError, ValueError) as exc:
            raise InputError(f"{self.path}: {_DOCUMENT}: 'params': {exc}") from None

        f = "fitted."
        self.keys("fitted", list(_FITTED), optional=_OPTIONAL_FITTED)
        model.kernel_ = self.kernel(f + "kernel_")
        model.noise_ = self.get(f + "noise_", "number")
        model.log_marginal_likelihood_ = self.get(f + "log_marginal_likelihood_", "number?")
        q = self.keys(f + "quadrature_", [x.name for x in dataclasses.fields(GaussHermite)])
        for name, kind in (("n_points", "int"), ("max_points", "int"), ("scale", "number?")):
            self.get(f"{f}quadrature_.{name}", kind)
        model.quadrature_ = GaussHermite(**q)
        model.classifier_ = self.plsc(f + "classifier_", PLSC)
        model.calibration_ = self.get(f + "calibration_", "str")
        updates = self.keys(f + "updates_", list(_UPDATES))
        for name, kind in _UPDATES.items():
            self.get(f"{f}updates_.{name}", kind)
        if not all(_is(v, "int") for v in updates["refreshed_at"]):
            raise self.fail(f + "updates_.refreshed_at", "expected ints")
        model.updates_ = updates
        model.n_scans_ = self.get(f + "n_scans_", "int")
        regions = self.get(f + "fit_regions_", "list?")
        if regions is not None:
            if not all(isinstance(r, list) and all(_is(v, "number") for v in r) for r in regions):
                raise self.fail(f + "fit_regions_", "expected lists of numbers")
            model.fit_regions_ = [tuple(float(v) for v in r) for r in regions]
        warned = self.get(f + "heading_warned_", "bool?")
        if warned is not None:
            model.heading_warned_ = warned
        if "variance_floor_" in self.doc["fitted"]:
            floor = self.get(f + "variance_floor_", "number?")
            if floor is not None:
                model.variance_floor_ = float(floor)

        s = "state."
        self.keys("state", list(_STATE))
        for name, kind in _STATE.items():
            self.get(s + name, kind)
        n = self.get(s + "n", "int")
        model.anchor_ = self.array("anchor_", "f", (dim,))
        lattice = self.get(s + "merge_resolution", "any")
        if (
            isinstance(lattice, list)
            and len(lattice) == 2
            and all(_is(v, "number") for v in lattice)
        ):
            lattice = (float(lattice[0]), float(lattice[1]))
        elif not (lattice is None or _is(lattice, "number")):
            raise self.fail(
                s + "merge_resolution", f"expected null, a number or [hits, free], got {lattice!r}"
            )
        state = self.doc["state"]
        for name, count in state["counts"].items():
            if not _is(count, "int"):
                raise self.fail(f"{s}counts.{name}", f"expected an int, got {count!r}")
        training = TrainingSet(
            self.array("mean", "f", (n, dim)),
            self.array("cov", "f", (n, dim, dim)),
            self.array("y", "f", (n,)),
            self.array("scan", "i", (n,)),
            {},
            self.array("weight", "f", (n,)),
        )
        model.state_ = MapState.restore(
            training,
            self.array("key", "i", (n,)),
            state["counts"],
            tiling=Tiling(self.array("tiling_origin", "f", (dim,)), float(state["tile_size"])),
            margin=state["margin"],
            merge_resolution=lattice,
            anchor=self.array("state_anchor", "f", (dim,)),
            seed=state["seed"],
            cache=state["cache"],
            tolerance=state["tolerance"],
        )
        info = dict(self.get("info", "dict"))
        for key in self.get("info_arrays", "list"):
            info[str(key)] = self.array(f"info.{key}", "n")
        semantic = self.semantic(model) if "semantic" in self.doc else None
        return SavedModel(model, version, info, semantic=semantic)

    def semantic(self, occupancy: Any) -> Any:
        """The semantic map of the document's ``semantic`` part, on ``occupancy``."""
        from gpom.core.semantic import HitLabels, SemanticGPMap

        s = "semantic."
        self.keys("semantic", ["estimator", "n", "n_classes", "params", "fitted"])
        if self.get(s + "estimator", "str") != "SemanticGPMap":
            raise self.fail(
                s + "estimator", f"unknown estimator {self.doc['semantic']['estimator']!r}"
            )
        n, k = self.get(s + "n", "int"), self.get(s + "n_classes", "int")
        if n < 1 or k < 1:
            raise self.fail(s + "n", f"expected hits and classes, got {n} and {k}")
        names = [p for p in _init_names(SemanticGPMap) if p != "occupancy"]
        params = {p: _tuples(v) for p, v in self.keys(s + "params", names).items()}
        if params["kernel"] is not None:
            params["kernel"] = self.kernel(s + "params.kernel")
        semantic = SemanticGPMap(occupancy, **params)
        try:
            semantic._check_params()
        except (InputError, TypeError, ValueError) as exc:
            raise InputError(f"{self.path}: {_DOCUMENT}: 'semantic.params': {exc}") from None
        f = s + "fitted."
        self.keys(s + "fitted", list(_SEMANTIC_FITTED))
        for name, kind in _SEMANTIC_FITTED.items():
            if name != "kernel_":
                setattr(semantic, name, self.get(f + name, kind))
        semantic.kernel_ = self.kernel(f + "kernel_")
        dim = occupancy.dim_
        a = "semantic."
        semantic.occupancy_ = occupancy
        semantic.classes_ = self.array(a + "classes_", "i", (k,))
        semantic.prior_ = self.array(a + "prior_", "f", (k,))
        semantic.confusion_ = self.array(a + "confusion_", "f", (k, k))
        semantic.hits_ = HitLabels(
            self.array(a + "mean", "f", (n, dim)),
            self.array(a + "cov", "f", (n, dim, dim)),
            self.array(a + "labels", "f", (n, k)),
            self.array(a + "weight", "f", (n,)),
            self.array(a + "key", "i", (n,)),
            self.array(a + "scan", "i", (n,)),
        )
        semantic.field_ = semantic._field(semantic.hits_, semantic.seed_)
        return semantic

    def kernel(self, key: str) -> Any:
        spec = self.keys(key, ["type", "params"])
        name = self.get(f"{key}.type", "str")
        cls = KERNELS.get(name)
        if cls is None:
            raise self.fail(
                f"{key}.type", f"unknown kernel {name!r} (gpom's: {', '.join(KERNELS)})"
            )
        names = cls.hyperparameter_names
        self.keys(f"{key}.params", [*names, *(f"{n}_bounds" for n in names)])
        kwargs: dict[str, Any] = {}
        for n in names:
            value = spec["params"][n]
            if isinstance(value, list) and all(_is(v, "number") for v in value):
                value = np.array(value, dtype=float)
            elif not _is(value, "number"):
                raise self.fail(f"{key}.params.{n}", f"expected a number or numbers, got {value!r}")
            kwargs[n] = value
            bounds = spec["params"][f"{n}_bounds"]
            if bounds != "fixed":
                if not (isinstance(bounds, list) and len(bounds) == 2) or not all(
                    _is(b, "number") for b in bounds
                ):
                    raise self.fail(
                        f"{key}.params.{n}_bounds",
                        f"expected [low, high] or 'fixed', got {bounds!r}",
                    )
                bounds = tuple(bounds)
            kwargs[f"{n}_bounds"] = bounds
        return cls(**kwargs)

    def plsc(self, key: str, cls: type) -> Any:
        self.keys(key, ["params", "offset_", "scale_", "beta_"])
        params = self.keys(f"{key}.params", _init_names(cls))
        plsc = cls(**{k: _tuples(v) for k, v in params.items()})
        plsc.offset_ = self.get(f"{key}.offset_", "number")
        plsc.scale_ = self.get(f"{key}.scale_", "number")
        beta = self.get(f"{key}.beta_", "list?")
        if beta is not None:
            if len(beta) != 3 or not all(_is(b, "number") for b in beta):
                raise self.fail(f"{key}.beta_", f"expected 3 numbers, got {beta!r}")
            plsc.beta_ = np.array(beta, dtype=float)
        return plsc


#: The fitted attributes in a model file, and the map state's settings with their kinds.
_FITTED = (
    "kernel_",
    "noise_",
    "log_marginal_likelihood_",
    "quadrature_",
    "classifier_",
    "calibration_",
    "updates_",
    "n_scans_",
    "fit_regions_",
    "heading_warned_",
)
#: Constructor parameters a model file may lack (written by a gpom before them), and the value
#: that gives what that gpom computed (not the parameter's default).
_LATER_PARAMS = {"free_far": None}
#: Fitted attributes a model file may lack (written by a gpom before them): left unset.
_OPTIONAL_FITTED = ("variance_floor_",)
_UPDATES = {
    "fitted_scans": "int",
    "updated_scans": "int",
    "merged_scans": "int",
    "hyperparameters": "str",
    "refreshed_at": "list",
}
_STATE = {
    "n": "int",
    "tile_size": "number",
    "margin": "number",
    "merge_resolution": "any",
    "seed": "int",
    "cache": "int",
    "tolerance": "number",
    "counts": "dict",
}


#: The semantic map's fitted attributes in a model file, with their kinds.
_SEMANTIC_FITTED = {
    "kernel_": "dict",
    "noise_": "number",
    "log_marginal_likelihood_": "number?",
    "beta_": "number",
    "gamma_": "number",
    "calibration_": "str",
    "n_scans_": "int",
}


def _is(value: Any, kind: str) -> bool:
    if kind == "any":
        return True
    if kind in ("number", "int"):
        if isinstance(value, bool):
            return False
        return isinstance(value, int) if kind == "int" else isinstance(value, int | float)
    return isinstance(value, {"str": str, "bool": bool, "dict": dict, "list": list}[kind])


def _tuples(value: Any) -> Any:
    """JSON lists back to the tuples of the constructor's parameters."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _load_pickle(path: Path, raw: bytes) -> SavedModel:
    """A model file of an earlier gpom (a pickle, format 2)."""
    from gpom.version import __version__

    try:
        payload = legacy_loads(raw)
    except Exception as exc:  # a pickle can fail in many ways; all mean "not a model file"
        raise InputError(
            f"{path}: not a gpom model file (cannot unpickle: {type(exc).__name__})"
        ) from None
    if not isinstance(payload, dict) or payload.get("magic") != _MAGIC:
        raise InputError(f"{path}: not a gpom model file")
    if payload.get("format") != _PICKLE_FORMAT:
        raise InputError(
            f"{path}: pickled model file format {payload.get('format')}, this gpom reads "
            f"{_PICKLE_FORMAT} (pickles) and {MODEL_FORMAT}"
        )
    version = str(payload.get("gpom_version"))
    if version != __version__:
        raise GpomError(
            f"{path}: saved by gpom {version}, this is gpom {__version__}: refit the map "
            "(gpom map ... --save-model)"
        )
    return SavedModel(payload["model"], version, payload.get("info", {}), pickled=True)
