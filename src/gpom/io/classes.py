"""Semantic classes: the names and colours of the class ids that labelled scans carry.

A :class:`ClassTable` lists the classes of a data set: their raw ids (what the scans' labels
hold), names and RGB colours, and optionally a ``learning_map``, raw id -> training id, that
merges raw classes into the classes a model is trained on. :func:`read_class_file` reads one
of two layouts, told apart by their keys:

gpom's own (``classes:``)::

    classes:
      0: {name: unlabeled, color: [0, 0, 0]}
      1: {name: ground, color: [128, 64, 128]}     # RGB, 0 to 255
      2: {name: tree}                              # no color: one of the default palette
    learning_map: {0: 0, 1: 1, 2: 2}               # optional: raw id -> training id
    ignore: 0                                      # optional: the training id to ignore

SemanticKITTI's ``semantic-kitti.yaml`` as it comes (``labels:``): ``labels`` (id -> name),
``color_map`` (id -> colour, **BGR** in that file; gpom keeps RGB), ``learning_map`` (raw id ->
training id 0..19), ``learning_map_inv`` (training id -> raw id) and ``learning_ignore``
(training id -> whether it is ignored). SemanticKITTI maps ``unlabeled`` (0) and ``outlier``
(1) to training id 0 and ignores training id 0: that is the table's :attr:`ClassTable.ignore`.
A SemanticKITTI file without ``learning_ignore`` ignores training id 0 the same way.

Without a class file, :meth:`ClassTable.from_labels` makes the ids found in the labels the
classes, named ``class N``, with the default palette (:func:`default_palette`).
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpom.errors import InputError

__all__ = ["ClassTable", "default_palette", "read_class_file"]


def default_palette(n: int) -> np.ndarray:
    """``n`` distinct RGB colours ``uint8 [n, 3]``, the same for the same ``n`` (hues a golden
    angle apart)."""
    hues = (np.arange(n) * 0.618033988749895) % 1.0
    rgb = [colorsys.hsv_to_rgb(h, 0.65, 0.9 if k % 2 else 0.75) for k, h in enumerate(hues)]
    return np.round(np.array(rgb, dtype=float).reshape(n, 3) * 255).astype(np.uint8)


def _id_map(mapping: Any, where: str) -> dict[int, int]:
    """A YAML mapping of integers to integers, keys and values checked."""
    if not isinstance(mapping, dict):
        raise InputError(f"{where}: expected a mapping of id: id, got {type(mapping).__name__}")
    out = {}
    for key, value in mapping.items():
        out[_int(key, f"{where}: key {key!r}")] = _int(value, f"{where}[{key!r}]")
    return out


def _int(value: Any, where: str) -> int:
    if isinstance(value, bool):
        raise InputError(f"{where}: expected an integer id, got {value!r}")
    try:
        out = int(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: expected an integer id, got {value!r}") from None
    if out != value and str(out) != str(value).strip():
        raise InputError(f"{where}: expected an integer id, got {value!r}")
    return out


def _color(value: Any, where: str) -> tuple[int, int, int]:
    if (
        not isinstance(value, list | tuple)
        or len(value) != 3
        or not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 for v in value)
    ):
        raise InputError(f"{where}: expected three integers 0 to 255, got {value!r}")
    return (int(value[0]), int(value[1]), int(value[2]))


@dataclass(frozen=True, eq=False)
class ClassTable:
    """The classes of a data set.

    Parameters
    ----------
    ids : the raw class ids ``int64 [C]`` (what the scans' labels hold), distinct.
    names : one name per id.
    colors : one RGB colour per id, ``uint8 [C, 3]``.
    learning_map : raw id -> training id, or None (the raw ids are the training ids).
    learning_map_inv : training id -> the raw id that stands for it (its name and colour), or
        None.
    ignore : the training id of labels to leave out (SemanticKITTI's unlabeled: 0), or None.
    """

    ids: np.ndarray
    names: tuple[str, ...]
    colors: np.ndarray
    learning_map: dict[int, int] | None = None
    learning_map_inv: dict[int, int] | None = None
    ignore: int | None = None

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids)
        if ids.ndim != 1 or (ids.size and ids.dtype.kind not in "iu"):
            raise InputError(
                f"ClassTable.ids: expected integer ids [C], got {ids.dtype} {ids.shape}"
            )
        ids = ids.astype(np.int64)
        if np.unique(ids).size != ids.size:
            raise InputError(f"ClassTable.ids: repeated ids in {ids.tolist()}")
        names = tuple(str(n) for n in self.names)
        if len(names) != ids.size:
            raise InputError(f"ClassTable.names: {len(names)} names for {ids.size} ids")
        colors = np.asarray(self.colors)
        if colors.shape != (ids.size, 3):
            raise InputError(
                f"ClassTable.colors: expected shape ({ids.size}, 3), got {colors.shape}"
            )
        if colors.size and (colors.min() < 0 or colors.max() > 255):
            raise InputError("ClassTable.colors: RGB values must lie in 0 to 255")
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "colors", colors.astype(np.uint8))
        for name in ("learning_map", "learning_map_inv"):
            mapping = getattr(self, name)
            if mapping is not None:
                object.__setattr__(self, name, _id_map(dict(mapping), f"ClassTable.{name}"))
        if self.ignore is not None:
            object.__setattr__(self, "ignore", _int(self.ignore, "ClassTable.ignore"))

    @classmethod
    def from_labels(cls, labels: np.ndarray) -> ClassTable:
        """The table whose classes are the distinct ids of ``labels`` (any shape), sorted,
        named ``class N``, coloured from :func:`default_palette`."""
        raw = np.asarray(labels)
        if raw.size and raw.dtype.kind not in "iu":
            raise InputError(f"ClassTable.from_labels: expected integer ids, got {raw.dtype}")
        ids = np.unique(raw.astype(np.int64))
        return cls(ids, tuple(f"class {i}" for i in ids), default_palette(ids.size))

    @property
    def n_classes(self) -> int:
        """The number of raw classes."""
        return int(self.ids.size)

    def name(self, class_id: int) -> str:
        """The name of the raw class ``class_id``."""
        return self.names[self._index(class_id)]

    def color(self, class_id: int) -> np.ndarray:
        """The RGB colour ``uint8 [3]`` of the raw class ``class_id``."""
        return self.colors[self._index(class_id)]

    def _index(self, class_id: int) -> int:
        where = np.flatnonzero(self.ids == int(class_id))
        if where.size == 0:
            raise InputError(f"ClassTable: no class {class_id} (classes {self.ids.tolist()})")
        return int(where[0])

    def map(self, labels: np.ndarray, unknown: int | None = None) -> np.ndarray:
        """The training ids ``int64`` (the shape of ``labels``) of raw class ids ``labels``,
        through the ``learning_map`` (without one, the ids of the table's classes map to
        themselves).

        ``unknown``: what an id the map (or the table) does not hold becomes; None: an
        :class:`~gpom.errors.InputError` that names those ids. SemanticKITTI's unlabeled (0)
        is in its map, to training id 0 (:attr:`ignore`); ``unknown=table.ignore`` treats
        other unknown ids the same way.
        """
        raw = np.asarray(labels)
        if raw.size and raw.dtype.kind not in "iu":
            raise InputError(f"ClassTable.map: expected integer class ids, got {raw.dtype}")
        raw = raw.astype(np.int64)
        if self.learning_map is None:
            keys, values = self.ids, self.ids
        else:
            keys = np.array(list(self.learning_map), dtype=np.int64)
            values = np.array(list(self.learning_map.values()), dtype=np.int64)
        order = np.argsort(keys)
        keys = np.append(keys[order], np.iinfo(np.int64).max)  # a sentinel: no id is known
        values = np.append(values[order], 0)
        pos = np.minimum(np.searchsorted(keys, raw), keys.size - 1)
        known = (keys[pos] == raw) & (pos < keys.size - 1)
        if not known.all() and unknown is None:
            missing = np.unique(raw[~known])
            shown = ", ".join(str(v) for v in missing[:10]) + (", ..." if missing.size > 10 else "")
            where = "learning_map" if self.learning_map is not None else "class table"
            raise InputError(
                f"ClassTable.map: {int((~known).sum())} labels with ids not in the {where} "
                f"({shown}); pass unknown= to give them a training id"
            )
        return np.where(known, values[pos], 0 if unknown is None else unknown).astype(np.int64)


def read_class_file(path: str | Path) -> ClassTable:
    """The :class:`ClassTable` of a class file: gpom's layout (``classes:``) or SemanticKITTI's
    ``semantic-kitti.yaml`` (``labels:`` and ``color_map:``; its BGR colours turned RGB); see
    the module notes."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such class file")
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise InputError(f"{path}: not a readable YAML file ({err})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a mapping with 'classes' or 'labels' and 'color_map'")
    if "classes" in doc:
        return _gpom_classes(doc, path)
    if "labels" in doc:
        return _semantickitti_classes(doc, path)
    raise InputError(
        f"{path}: neither gpom's class file (a 'classes' key) nor SemanticKITTI's (a 'labels' "
        f"key); keys: {sorted(map(str, doc))}"
    )


def _gpom_classes(doc: dict, path: Path) -> ClassTable:
    classes = doc["classes"]
    if not isinstance(classes, dict) or not classes:
        raise InputError(f"{path}: field classes: expected a mapping of id: {{name, color}}")
    ids, names, colors = [], [], []
    palette = default_palette(len(classes))
    for k, (key, entry) in enumerate(classes.items()):
        class_id = _int(key, f"{path}: field classes: key {key!r}")
        where = f"{path}: field classes[{class_id}]"
        if isinstance(entry, str):
            entry = {"name": entry}
        if not isinstance(entry, dict):
            raise InputError(f"{where}: expected a name or {{name, color}}, got {entry!r}")
        unknown = sorted(set(entry) - {"name", "color"})
        if unknown:
            raise InputError(f"{where}: unknown keys {unknown} (known: name, color)")
        ids.append(class_id)
        names.append(str(entry.get("name", f"class {class_id}")))
        color = entry.get("color")
        colors.append(palette[k] if color is None else _color(color, f"{where}.color"))
    learning_map = doc.get("learning_map")
    if learning_map is not None:
        learning_map = _id_map(learning_map, f"{path}: field learning_map")
    ignore = doc.get("ignore")
    if ignore is not None:
        ignore = _int(ignore, f"{path}: field ignore")
    return _table(path, ids, names, colors, learning_map, None, ignore)


def _semantickitti_classes(doc: dict, path: Path) -> ClassTable:
    labels = doc["labels"]
    if not isinstance(labels, dict) or not labels:
        raise InputError(f"{path}: field labels: expected a mapping of id: name")
    bgr = doc.get("color_map")
    if not isinstance(bgr, dict):
        raise InputError(f"{path}: field color_map: expected a mapping of id: [b, g, r]")
    ids, names, colors = [], [], []
    for key, name in labels.items():
        class_id = _int(key, f"{path}: field labels: key {key!r}")
        if key not in bgr:
            raise InputError(f"{path}: field color_map: no colour for label {class_id}")
        b, g, r = _color(bgr[key], f"{path}: field color_map[{class_id}]")
        ids.append(class_id)
        names.append(str(name))
        colors.append((r, g, b))
    maps = {}
    for name in ("learning_map", "learning_map_inv"):
        maps[name] = None if doc.get(name) is None else _id_map(doc[name], f"{path}: field {name}")
    ignore = None
    flags = doc.get("learning_ignore")
    if flags is not None:
        if not isinstance(flags, dict):
            raise InputError(f"{path}: field learning_ignore: expected a mapping of id: bool")
        ignored = sorted(
            _int(k, f"{path}: field learning_ignore: key {k!r}") for k, v in flags.items() if v
        )
        if len(ignored) > 1:
            raise InputError(f"{path}: field learning_ignore: several ignored ids {ignored}")
        ignore = ignored[0] if ignored else None
    elif maps["learning_map"] is not None and 0 in maps["learning_map"].values():
        ignore = 0  # SemanticKITTI's convention: training id 0 is unlabeled
    return _table(path, ids, names, colors, maps["learning_map"], maps["learning_map_inv"], ignore)


def _table(path, ids, names, colors, learning_map, learning_map_inv, ignore) -> ClassTable:
    try:
        return ClassTable(
            np.array(ids, dtype=np.int64),
            tuple(names),
            np.array(colors, dtype=np.uint8).reshape(-1, 3),
            learning_map,
            learning_map_inv,
            ignore,
        )
    except InputError as err:
        raise InputError(f"{path}: {err}") from None
