"""Query points in, point predictions out: the CSV files of ``gpom query MODEL --points``.

:func:`read_points` reads ``x, y`` points (``x, y, z`` for a 3-D map) from a CSV file: a header
line naming the columns ``x`` and ``y`` (and ``z``; in any order, any other columns ignored) or
no header and two (three) columns; blank lines and lines starting with ``#`` are skipped; plain,
gzip or zip files. Every error names the file, the line and the field, e.g.
``pts.csv:7: field 'y': expected a number, got 'abc'``.

:func:`write_point_predictions` writes ``x,y[,z],p,variance,class`` per point, atomically:
floats in their shortest exact form (they read back bit for bit), ``class`` as the code of
:class:`~gpom.core.classifier.Occupancy` (0 free, 1 occupied, 2 unsure). A semantic map's
(:class:`PointSemantics`) adds ``p_free``, ``p_<id>`` for each class id (in the map's class
order), ``label`` (the code of ``semantic.npz``: 0 free, ``k`` the class of the ``k``-th
``p_<id>`` column, ``K + 1`` unsure) and ``entropy`` (of ``p_free, p_<id>...``, in nats).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gpom.core.geometry import MAX_COORDINATE
from gpom.errors import InputError
from gpom.io._text import open_text, text_lines
from gpom.utils.files import write_text

__all__ = ["COLUMNS", "PointSemantics", "read_points", "write_point_predictions"]

COLUMNS = ("x", "y", "p", "variance", "class")
"""The header of a planar map's predictions file (a 3-D map's has ``z`` after ``y``)."""


@dataclass(frozen=True)
class PointSemantics:
    """A semantic map's predictions at query points: the ``class_ids [K]``, ``proba [M, K + 1]``
    (column 0 ``P(free)``, column ``k`` ``P(class_ids[k - 1])``), ``label [M]`` (0 free, ``k``
    the class ``class_ids[k - 1]``, ``K + 1`` unsure) and ``entropy [M]`` (nats)."""

    class_ids: np.ndarray
    proba: np.ndarray
    label: np.ndarray
    entropy: np.ndarray

    def columns(self) -> list[str]:
        """The header's semantic columns."""
        return ["p_free", *(f"p_{int(c)}" for c in self.class_ids), "label", "entropy"]


def _number(token: str) -> float | None:
    try:
        return float(token)
    except ValueError:
        return None


def read_points(path: str | Path, dim: int = 2) -> np.ndarray:
    """The points ``[M, dim]`` (x, y; with ``dim`` 3 also z) of the CSV file at ``path``.

    Raises :class:`~gpom.errors.InputError` naming the file, line and field for a value that is
    not a finite number, a missing column, a short line, or a file without points.
    """
    axes = ("x", "y", "z")[:dim]
    with open_text(path, (".csv", ".txt")) as (name, stream):
        where = [0]

        def content() -> Iterator[str]:
            for lineno, text in text_lines(name, stream):
                if lineno == 1:
                    text = text.lstrip("\ufeff")  # a byte-order mark (spreadsheets write one)
                stripped = text.strip()
                if stripped and not stripped.startswith("#"):
                    where[0] = lineno
                    yield stripped

        rows = csv.reader(content(), skipinitialspace=True)
        try:
            columns = _rows(rows, name, where, axes)
        except csv.Error as exc:
            raise InputError(f"{name}:{where[0]}: not a CSV line ({exc})") from None
    if not columns[0]:
        raise InputError(
            f"{name}: no points (expected lines {','.join(axes)} after an optional header)"
        )
    return np.column_stack([np.array(c, dtype=float) for c in columns])


def _rows(
    rows: Iterator[list[str]], name: str, where: list[int], axes: tuple[str, ...] = ("x", "y")
) -> list[list]:
    out: list[list[float]] = [[] for _ in axes]
    first = next(rows, None)
    if first is None:
        return out
    first = [token.strip() for token in first]
    listed = " and ".join([", ".join(axes[:-1]), axes[-1]])
    plain = ",".join(axes)
    n = len(axes)
    if all(_number(token) is not None for token in first):  # no header: x,y(,z)
        if len(first) != n:
            raise InputError(
                f"{name}:{where[0]}: expected a header line naming the columns {listed}, or "
                f"{'two' if n == 2 else 'three'} columns {plain}; got {len(first)} numbers"
            )
        index, width = list(range(n)), n
        data = [first]
    else:
        names = [token.lower() for token in first]
        for column in axes:
            if names.count(column) == 0:
                raise InputError(
                    f"{name}:{where[0]}: no column {column!r} in the header "
                    f"({', '.join(first)}); expected a header naming the columns {listed}, or "
                    f"{'two' if n == 2 else 'three'} columns {plain} without one"
                )
            if names.count(column) > 1:
                raise InputError(f"{name}:{where[0]}: column {column!r} appears twice")
        index, width = [names.index(a) for a in axes], len(first)
        data = []

    def parse(row: list[str]) -> None:
        if len(row) != width:
            raise InputError(
                f"{name}:{where[0]}: expected {width} fields, got {len(row)} ({','.join(row)!r})"
            )
        for k, column, values in zip(index, axes, out, strict=True):
            token = row[k].strip()
            value = _number(token)
            if value is None:
                raise InputError(
                    f"{name}:{where[0]}: field {column!r}: expected a number, got {token!r}"
                )
            if not math.isfinite(value):
                raise InputError(
                    f"{name}:{where[0]}: field {column!r}: expected a finite number, got {token!r}"
                )
            if abs(value) > MAX_COORDINATE:
                raise InputError(
                    f"{name}:{where[0]}: field {column!r}: {token} is beyond {MAX_COORDINATE:g} m "
                    "of the map's origin (absurd coordinates)"
                )
            values.append(value)

    for row in data:
        parse(row)
    for row in rows:
        parse(row)
    return out


def write_point_predictions(
    path: str | Path,
    points: np.ndarray,
    p: np.ndarray,
    variance: np.ndarray,
    classes: np.ndarray,
    semantic: PointSemantics | None = None,
) -> Path:
    """Write ``x,y,p,variance,class`` lines (``x,y,z,...`` for 3-D points; with that header)
    to ``path``, atomically; with ``semantic``, its columns after them (module notes).

    Parameters
    ----------
    points : ``[M, 2]`` or ``[M, 3]`` query points.
    p : ``[M]`` probability of occupancy.
    variance : ``[M]`` latent variance.
    classes : ``[M]`` :class:`~gpom.core.classifier.Occupancy` codes (0 free, 1 occupied, 2 unsure).
    semantic : a semantic map's predictions at the points, or None.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise InputError(f"points: expected an array [M, 2] or [M, 3], got shape {points.shape}")
    m = len(points)
    columns = {"p": p, "variance": variance, "classes": classes}
    if semantic is not None:
        columns.update(label=semantic.label, entropy=semantic.entropy)
        k = len(semantic.class_ids)
        if np.shape(semantic.proba) != (m, k + 1):
            raise InputError(f"proba: expected shape ({m}, {k + 1}), got {semantic.proba.shape}")
    for key, value in columns.items():
        if np.shape(value) != (m,):
            raise InputError(f"{key}: expected shape ({m},), got {np.shape(value)}")
    floats = [*points.T, np.asarray(p, float), np.asarray(variance, float)]
    codes = np.asarray(classes).astype(int).tolist()
    header = list(COLUMNS if points.shape[1] == 2 else ("x", "y", "z", *COLUMNS[2:]))
    # repr: the shortest text that reads back as the same float
    rows = [
        ",".join(repr(v) for v in row) + f",{c}"
        for *row, c in zip(*(a.tolist() for a in floats), codes, strict=True)
    ]
    if semantic is not None:
        header += semantic.columns()
        proba = np.asarray(semantic.proba, float).tolist()
        label = np.asarray(semantic.label).astype(int).tolist()
        entropy = np.asarray(semantic.entropy, float).tolist()
        rows = [
            f"{row},{','.join(map(repr, q))},{c},{e!r}"
            for row, q, c, e in zip(rows, proba, label, entropy, strict=True)
        ]
    return write_text(path, "\n".join([",".join(header), *rows]) + "\n")
