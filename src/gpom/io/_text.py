"""Line-oriented text logs: open plain, gzip or zip files as a stream of lines; parse fields.

Every parse error names the file, the line number, the message type and the field, e.g.
``killian.g2o:1234: ROBOTLASER1 field 'num_readings': expected an integer, got 'abc'``.

Bad values that do not make a line unreadable (an invalid range reading, a pose beyond
:data:`MAX_POSE_XY`) are counted in a :class:`Tally` that keeps where the first one is, for the
reader's one warning per log.
"""

from __future__ import annotations

import gzip
import io
import math
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from gpom.core.geometry import MAX_COORDINATE
from gpom.errors import InputError

__all__ = [
    "MAX_POSE_XY",
    "AbsurdPose",
    "Line",
    "Tally",
    "counted",
    "invalid_readings",
    "open_text",
    "text_lines",
]

ZIP_MAGIC = b"PK\x03\x04"
GZIP_MAGIC = b"\x1f\x8b"

MAX_POSE_XY = MAX_COORDINATE
"""Largest sane ``|x|`` or ``|y|`` of a pose in a log [m]:
:data:`gpom.core.geometry.MAX_COORDINATE`."""


def _zip_member(zf: zipfile.ZipFile, path: Path, suffixes: tuple[str, ...]) -> str:
    """The one data file in a zip archive (macOS resource forks and folders ignored)."""
    names = [
        n
        for n in zf.namelist()
        if not n.endswith("/") and not n.startswith("__MACOSX/") and "/._" not in f"/{n}"
    ]
    if suffixes:
        matching = [n for n in names if n.lower().endswith(suffixes)]
        names = matching or names
    if len(names) != 1:
        raise InputError(f"{path}: expected one data file in the zip archive, found {names}")
    return names[0]


@contextmanager
def open_text(
    path: str | Path, suffixes: tuple[str, ...] = ()
) -> Iterator[tuple[str, io.TextIOBase]]:
    """Open a text log, streaming: plain, gzip, or a zip archive holding one data file.

    Parameters
    ----------
    path : the file.
    suffixes : inside a zip archive, prefer the member whose name ends with one of these.

    Yields
    ------
    (name, stream) : the name used in error messages (``archive.zip[member]`` for a zip) and a
        text stream to iterate line by line.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with path.open("rb") as fh:
        magic = fh.read(4)
    if magic.startswith(ZIP_MAGIC):
        try:
            zf = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise InputError(f"{path}: corrupt or truncated zip archive ({exc})") from None
        with zf:
            member = _zip_member(zf, path, suffixes)
            with zf.open(member) as raw:
                yield f"{path}[{member}]", io.TextIOWrapper(raw, encoding="utf-8", errors="replace")
    elif magic.startswith(GZIP_MAGIC):
        with gzip.open(path, "rt", encoding="utf-8", errors="replace") as fh:
            yield str(path), fh
    else:
        with path.open("r", encoding="utf-8", errors="replace") as fh:
            yield str(path), fh


def text_lines(name: str, stream: io.TextIOBase) -> Iterator[tuple[int, str]]:
    """``(line number, line)`` pairs from ``stream``, 1-based; decompression errors named."""
    lineno = 0
    try:
        for lineno, text in enumerate(stream, start=1):
            yield lineno, text
    except (EOFError, zipfile.BadZipFile, zlib.error, gzip.BadGzipFile, OSError) as exc:
        raise InputError(
            f"{name}: file is truncated or corrupt after line {lineno} "
            f"({type(exc).__name__}: {exc})"
        ) from None


class AbsurdPose(InputError):
    """A finite pose beyond :data:`MAX_POSE_XY`. Readers drop the message (counted, with a
    warning) where they can do without it; uncaught it is the error of its line.

    Parameters
    ----------
    message : the error, located at the line.
    where : ``file:line field 'name[k]'``, for the reader's warning.
    """

    def __init__(self, message: str, where: str) -> None:
        super().__init__(message)
        self.where = where


class Tally:
    """How many bad values of one kind a log has, and where the first one is."""

    __slots__ = ("count", "first")

    def __init__(self) -> None:
        self.count = 0
        self.first = ""

    def add(self, where: str, count: int = 1) -> None:
        """Count ``count`` bad values; ``where`` (``file:line field 'name'``) if the first."""
        if count > 0:
            self.first = self.first or where
            self.count += count

    def __bool__(self) -> bool:
        return self.count > 0


def counted(count: int, noun: str) -> str:
    """``"1 scan"``, ``"3 scans"``: a count and its noun, plural unless one."""
    return f"{count} {noun}{'' if count == 1 else 's'}"


def invalid_readings(ranges: np.ndarray) -> np.ndarray:
    """Readings that measure nothing, ``[n]`` bool: NaN, negative (``-inf`` too) or zero
    (a laser log's "no measurement"; not a hit at the sensor). ``inf`` is a no-return."""
    return ~(ranges > 0)


class Line:
    """The whitespace-separated fields of one log line, with precise parse errors.

    Parameters
    ----------
    source : file name for messages.
    lineno : 1-based line number.
    tokens : the fields; ``tokens[0]`` is the message type.
    """

    __slots__ = ("lineno", "source", "tag", "tokens")

    def __init__(self, source: str, lineno: int, tokens: list[str]) -> None:
        self.source = source
        self.lineno = lineno
        self.tokens = tokens
        self.tag = tokens[0]

    def error(self, message: str) -> InputError:
        """An :class:`InputError` located at this line."""
        return InputError(f"{self.source}:{self.lineno}: {self.tag} {message}")

    def where(self, field: str) -> str:
        """``file:line field 'field'``: where a warning's first bad value is."""
        return f"{self.source}:{self.lineno} field '{field}'"

    def need(self, count: int, what: str) -> None:
        """Raise unless the line has at least ``count`` fields (the tag included)."""
        if len(self.tokens) < count:
            raise self.error(
                f"line is truncated: expected at least {count} fields ({what}), "
                f"got {len(self.tokens)}"
            )

    def _token(self, index: int, field: str) -> str:
        if index >= len(self.tokens):
            raise self.error(f"line is truncated: field '{field}' is missing")
        return self.tokens[index]

    def int(self, index: int, field: str, minimum: int | None = None) -> int:
        """Field ``index`` as an integer (at least ``minimum``)."""
        token = self._token(index, field)
        try:
            value = int(token)
        except ValueError:
            raise self.error(f"field '{field}': expected an integer, got {token!r}") from None
        if minimum is not None and value < minimum:
            raise self.error(f"field '{field}': expected an integer >= {minimum}, got {value}")
        return value

    def float(self, index: int, field: str, finite: bool = True) -> float:
        """Field ``index`` as a float (finite unless ``finite=False``)."""
        token = self._token(index, field)
        try:
            value = float(token)
        except ValueError:
            raise self.error(f"field '{field}': expected a number, got {token!r}") from None
        if finite and not math.isfinite(value):
            raise self.error(f"field '{field}': expected a finite number, got {token!r}")
        return value

    def floats(self, start: int, count: int, field: str, finite: bool = True) -> np.ndarray:
        """Fields ``start .. start+count-1`` as a float array ``[count]``."""
        tokens = self.tokens[start : start + count]
        if len(tokens) < count:
            raise self.error(
                f"line is truncated: field '{field}' expects {count} values, got {len(tokens)}"
            )
        try:
            values = np.array(tokens, dtype=float)
        except ValueError:
            for k, token in enumerate(tokens):
                try:
                    float(token)
                except ValueError:
                    raise self.error(
                        f"field '{field}[{k}]': expected a number, got {token!r}"
                    ) from None
            raise  # pragma: no cover (np.array and float disagree)
        if finite and not np.isfinite(values).all():
            k = int(np.flatnonzero(~np.isfinite(values))[0])
            raise self.error(f"field '{field}[{k}]': expected a finite number, got {tokens[k]!r}")
        return values

    def pose(self, start: int, field: str) -> np.ndarray:
        """Fields ``start .. start+2`` as a finite pose ``(x, y, theta)``, shape ``[3]``.

        Raises :class:`InputError` for a non-finite field, :class:`AbsurdPose` for ``|x|`` or
        ``|y|`` beyond :data:`MAX_POSE_XY`.
        """
        pose = np.array([self.float(start + k, f"{field}[{k}]") for k in range(3)])
        for k in (0, 1):
            if abs(pose[k]) > MAX_POSE_XY:
                name = f"{field}[{k}]"
                raise AbsurdPose(
                    f"{self.source}:{self.lineno}: {self.tag} field '{name}': "
                    f"{self.tokens[start + k]} is beyond {MAX_POSE_XY:g} m (an absurd pose)",
                    self.where(name),
                )
        return pose
