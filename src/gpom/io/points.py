"""Query points in, point predictions out: the CSV files of ``gpom query MODEL --points``.

:func:`read_points` reads ``x, y`` points from a CSV file: a header line naming the columns ``x``
and ``y`` (in any order, any other columns ignored) or no header and two columns ``x,y``; blank
lines and lines starting with ``#`` are skipped; plain, gzip or zip files. Every error names the
file, the line and the field, e.g. ``pts.csv:7: field 'y': expected a number, got 'abc'``.

:func:`write_point_predictions` writes ``x,y,p,variance,class`` per point, atomically: floats in
their shortest exact form (they read back bit for bit), ``class`` as the code of
:class:`~gpom.classifier.Occupancy` (0 free, 1 occupied, 2 unsure).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from gpom.errors import InputError
from gpom.io._atomic import write_text
from gpom.io._text import open_text, text_lines

__all__ = ["COLUMNS", "read_points", "write_point_predictions"]

COLUMNS = ("x", "y", "p", "variance", "class")
"""The header of a predictions file."""


def _number(token: str) -> float | None:
    try:
        return float(token)
    except ValueError:
        return None


def read_points(path: str | Path) -> np.ndarray:
    """The points ``[M, 2]`` (x, y) of the CSV file at ``path``.

    Raises :class:`~gpom.errors.InputError` naming the file, line and field for a value that is
    not a finite number, a missing ``x`` or ``y`` column, a short line, or a file without points.
    """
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
            xs, ys = _rows(rows, name, where)
        except csv.Error as exc:
            raise InputError(f"{name}:{where[0]}: not a CSV line ({exc})") from None
    if not xs:
        raise InputError(f"{name}: no points (expected lines x,y after an optional header)")
    return np.column_stack([np.array(xs, dtype=float), np.array(ys, dtype=float)])


def _rows(rows: Iterator[list[str]], name: str, where: list[int]) -> tuple[list, list]:
    xs: list[float] = []
    ys: list[float] = []
    first = next(rows, None)
    if first is None:
        return xs, ys
    first = [token.strip() for token in first]
    if all(_number(token) is not None for token in first):  # no header: x,y
        if len(first) != 2:
            raise InputError(
                f"{name}:{where[0]}: expected a header line naming the columns x and y, or two "
                f"columns x,y; got {len(first)} numbers"
            )
        ix, iy, width = 0, 1, 2
        data = [first]
    else:
        names = [token.lower() for token in first]
        for column in ("x", "y"):
            if names.count(column) == 0:
                raise InputError(
                    f"{name}:{where[0]}: no column {column!r} in the header "
                    f"({', '.join(first)}); expected a header naming the columns x and y, or "
                    "two columns x,y without one"
                )
            if names.count(column) > 1:
                raise InputError(f"{name}:{where[0]}: column {column!r} appears twice")
        ix, iy, width = names.index("x"), names.index("y"), len(first)
        data = []

    def parse(row: list[str]) -> None:
        if len(row) != width:
            raise InputError(
                f"{name}:{where[0]}: expected {width} fields, got {len(row)} ({','.join(row)!r})"
            )
        for index, column, out in ((ix, "x", xs), (iy, "y", ys)):
            token = row[index].strip()
            value = _number(token)
            if value is None:
                raise InputError(
                    f"{name}:{where[0]}: field {column!r}: expected a number, got {token!r}"
                )
            if not math.isfinite(value):
                raise InputError(
                    f"{name}:{where[0]}: field {column!r}: expected a finite number, got {token!r}"
                )
            out.append(value)

    for row in data:
        parse(row)
    for row in rows:
        parse(row)
    return xs, ys


def write_point_predictions(
    path: str | Path,
    points: np.ndarray,
    p: np.ndarray,
    variance: np.ndarray,
    classes: np.ndarray,
) -> Path:
    """Write ``x,y,p,variance,class`` lines (with that header) to ``path``, atomically.

    Parameters
    ----------
    points : ``[M, 2]`` query points.
    p : ``[M]`` probability of occupancy.
    variance : ``[M]`` latent variance.
    classes : ``[M]`` :class:`~gpom.classifier.Occupancy` codes (0 free, 1 occupied, 2 unsure).
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2:
        raise InputError(f"points: expected an array [M, 2], got shape {points.shape}")
    m = len(points)
    columns = {"p": p, "variance": variance, "classes": classes}
    for key, value in columns.items():
        if np.shape(value) != (m,):
            raise InputError(f"{key}: expected shape ({m},), got {np.shape(value)}")
    floats = [points[:, 0], points[:, 1], np.asarray(p, float), np.asarray(variance, float)]
    codes = np.asarray(classes).astype(int).tolist()
    lines = [",".join(COLUMNS)]
    # repr: the shortest text that reads back as the same float
    lines += [
        f"{x!r},{y!r},{pr!r},{v!r},{c}"
        for x, y, pr, v, c in zip(*(a.tolist() for a in floats), codes, strict=True)
    ]
    return write_text(path, "\n".join(lines) + "\n")
