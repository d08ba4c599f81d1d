"""Atomic file writes: write a temporary file beside the target, then rename it into place.

A reader (or a run that was killed halfway) never sees half a file: the target either keeps its
old content or has the new one whole. The temporary name starts with a dot and ends with
``.tmp``, so a folder can be cleaned of the leftovers of a killed writer (:func:`remove_stale`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_open", "atomic_path", "remove_stale", "write_bytes", "write_text"]

_SUFFIX = ".tmp"


def _temp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}{_SUFFIX}")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path``, on error remove
    it. For writers that want a file name (``savefig``, ``tifffile.imwrite``)."""
    path = Path(path)
    tmp = _temp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_open(path: str | Path) -> Iterator[BinaryIO]:
    """Open a temporary file beside ``path`` for binary writing; rename it into place on success."""
    with atomic_path(path) as tmp, tmp.open("wb") as fh:
        yield fh


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path) as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def remove_stale(folder: str | Path) -> int:
    """Remove the temporary files that killed writers left in ``folder``; return how many."""
    count = 0
    for tmp in Path(folder).glob(f".*{_SUFFIX}"):
        tmp.unlink(missing_ok=True)
        count += 1
    return count
