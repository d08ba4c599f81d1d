"""Fitted models on disk: :func:`save_model` / :func:`load_model` (``gpom map --save-model``,
``gpom query MODEL``).

A model file is a pickle of the fitted :class:`~gpom.mapper.GPOccupancyMap` with a format
version, the gpom version that wrote it and a dictionary of facts about the run (trajectory,
bounds, resolution, configuration). Loading refuses another format version, and by default
another gpom version: a fitted model's attributes may change between releases, so refit rather
than trust an old pickle.

.. warning:: Unpickling runs code chosen by whoever wrote the file. Load model files only from
   sources you trust (your own runs), never from the internet.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpom.errors import GpomError, InputError
from gpom.io._atomic import write_bytes

__all__ = ["MODEL_FORMAT", "SavedModel", "load_model", "save_model"]

MODEL_FORMAT = 2
"""Version of the model file layout; bumped when it changes (2: the map state, `state_`)."""

_MAGIC = "gpom-model"


@dataclass
class SavedModel:
    """A model file's content: the fitted ``model``, the ``gpom_version`` that wrote it and
    ``info`` (e.g. ``trajectory [N, 2]``, ``bounds``, ``resolution``, ``config``)."""

    model: Any
    gpom_version: str
    info: dict = field(default_factory=dict)


def model_bytes(model: Any, info: dict | None = None) -> bytes:
    """The bytes of a model file for ``model`` (fitted) and ``info``."""
    from gpom import __version__

    if not hasattr(model, "classifier_"):
        raise InputError("save_model: the model is not fitted")
    payload = {
        "magic": _MAGIC,
        "format": MODEL_FORMAT,
        "gpom_version": __version__,
        "model": model,
        "info": dict(info or {}),
    }
    return pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)


def save_model(path: str | Path, model: Any, info: dict | None = None) -> Path:
    """Write a fitted model (and ``info``) to ``path``, atomically."""
    return write_bytes(path, model_bytes(model, info))


def load_model(path: str | Path, check_version: bool = True) -> SavedModel:
    """Read a model file written by :func:`save_model`. Trusted files only (see the module note).

    Parameters
    ----------
    path : the file.
    check_version : refuse a file written by another gpom version.
    """
    from gpom import __version__

    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the model file ({exc.strerror})") from None
    try:
        payload = pickle.loads(raw)
    except Exception as exc:  # a pickle can fail in many ways; all mean "not a model file"
        raise InputError(
            f"{path}: not a gpom model file (cannot unpickle: {type(exc).__name__})"
        ) from None
    if not isinstance(payload, dict) or payload.get("magic") != _MAGIC:
        raise InputError(f"{path}: not a gpom model file")
    if payload.get("format") != MODEL_FORMAT:
        raise InputError(
            f"{path}: model file format {payload.get('format')}, this gpom reads {MODEL_FORMAT}"
        )
    version = str(payload.get("gpom_version"))
    if check_version and version != __version__:
        raise GpomError(
            f"{path}: saved by gpom {version}, this is gpom {__version__}: refit the map "
            "(gpom map ... --save-model)"
        )
    return SavedModel(payload["model"], version, payload.get("info", {}))
