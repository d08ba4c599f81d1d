"""Query points in, point predictions out: the CSV files of ``gpom query MODEL --points``.

:func:`read_points` reads ``x, y`` points (``x, y, z`` for a 3-D map) from a CSV file: a header
line naming the columns ``x`` and ``y`` (and ``z``; in any order, any other columns ignored) or
no header and two (three) columns; blank lines and lines starting with ``#`` are skipped; plain,
gzip or zip files. Every error names the file, the line and the field, e.g.
``pts.csv:7: field 'y': expected a number, got 'abc'``.

:func:`write_point_predictions` writes ``x,y[,z],p,variance,class`` per point, atomically:
floats in their shortest exact form (they read back bit for bit), ``class`` as the code of
:class:`~gpom.core.classifier.Occupancy` (0 free, 1 occupied, 2 unsure).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from gpom.core.geometry import MAX_COORDINATE
from gpom.errors import InputError
from gpom.io._text import open_text, text_lines
from gpom.utils.files import write_text

__all__ = ["COLUMNS", "read_points", "write_point_predictions"]

COLUMNS = ("x", "y", "p", "variance", "class")
"""The header of a planar map's predictions file (a 3-D map's has ``z`` after ``y``)."""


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
) -> Path:
    """Write ``x,y,p,variance,class`` lines (``x,y,z,...`` for 3-D points; with that header)
    to ``path``, atomically.

    Parameters
    ----------
    points : ``[M, 2]`` or ``[M, 3]`` query points.
    p : ``[M]`` probability of occupancy.
    variance : ``[M]`` latent variance.
    classes : ``[M]`` :class:`~gpom.core.classifier.Occupancy` codes (0 free, 1 occupied, 2 unsure).
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise InputError(f"points: expected an array [M, 2] or [M, 3], got shape {points.shape}")
    m = len(points)
    columns = {"p": p, "variance": variance, "classes": classes}
    for key, value in columns.items():
        if np.shape(value) != (m,):
            raise InputError(f"{key}: expected shape ({m},), got {np.shape(value)}")
    floats = [*points.T, np.asarray(p, float), np.asarray(variance, float)]
    codes = np.asarray(classes).astype(int).tolist()
    header = COLUMNS if points.shape[1] == 2 else ("x", "y", "z", *COLUMNS[2:])
    lines = [",".join(header)]
    # repr: the shortest text that reads back as the same float
    lines += [
        ",".join(repr(v) for v in row) + f",{c}"
        for *row, c in zip(*(a.tolist() for a in floats), codes, strict=True)
    ]
    return write_text(path, "\n".join(lines) + "\n")
