"""Finished tiles of a query kept in a folder, so that a run that was stopped resumes where it
was.

A :class:`TileStore` keeps finished tiles in a folder (one checksummed record per tile, appended
as it finishes) with ``tiles.json`` naming the query they belong to (:func:`grid_key`,
:func:`model_digest`); opened for another query, it is emptied.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import pickle
import struct
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gpom.utils.files import remove_stale, write_text

__all__ = [
    "TileStore",
    "grid_key",
    "model_digest",
    "remove_tiles",
    "stored_tiles",
]

logger = logging.getLogger(__name__)


_RECORD = struct.Struct("<4sqqqqI")  # magic, band, ix, iy, number of points, crc32 of the payload
_MAGIC = b"GPT2"
TILES_FILE = "tiles.bin"
META_FILE = "tiles.json"

TileKey = tuple[int, int, int]  # (band, ix, iy)


def _read_records(path: Path) -> tuple[dict[TileKey, tuple[int, int]], int]:
    """Where the complete, intact records of a tile file are, ``{(band, ix, iy): (offset of
    the payload, number of points)}``, and the length of that valid prefix. The file is read
    record by record (a resumed huge map is not held in memory)."""
    done: dict[TileKey, tuple[int, int]] = {}
    pos = 0
    try:
        fh = path.open("rb")
    except FileNotFoundError:
        return done, 0
    with fh:
        while True:
            head = fh.read(_RECORD.size)
            if len(head) < _RECORD.size:
                break
            magic, band, ix, iy, n, crc = _RECORD.unpack(head)
            if magic != _MAGIC or n < 0:
                break
            payload = fh.read(16 * n)
            if len(payload) < 16 * n or zlib.crc32(payload) != crc:
                break
            done[(band, ix, iy)] = (pos + _RECORD.size, n)
            pos += _RECORD.size + 16 * n
    return done, pos


class TileStore:
    """Finished tiles of one query in ``folder``, for a run that is stopped and started again.

    Tiles are appended to one file, ``tiles.bin``, as they finish: a record per tile (its band
    and index, its number of points, a CRC-32, then the latent mean and variance as float64;
    a tile is read back only when it is asked for), handed to
    the operating system at once, so a process killed at any moment (``kill -9`` included)
    leaves every finished tile readable; a record cut short by the kill fails its length or
    checksum and is dropped when the store is opened again. (One file rather than one per
    tile: creating, renaming and removing tens of thousands of small files cost a third of a
    long run's time.) ``tiles.json`` names the query the tiles belong to.

    Parameters
    ----------
    folder : created if needed.
    key : names the query (model and points); the tiles of another key are removed.
    """

    def __init__(self, folder: str | Path, key: str) -> None:
        self.folder = Path(folder)
        self.key = key
        self.folder.mkdir(parents=True, exist_ok=True)
        remove_stale(self.folder)
        meta, data = self.folder / META_FILE, self.folder / TILES_FILE
        try:
            old = json.loads(meta.read_text())["key"]
        except (OSError, ValueError, KeyError, TypeError):
            old = None
        if old != key:
            if data.exists():
                logger.info("%s: tiles of another query removed", self.folder)
            data.unlink(missing_ok=True)
            from gpom.version import __version__

            write_text(meta, json.dumps({"key": key, "gpom": __version__}) + "\n")
        self._done, valid = _read_records(data)
        if data.exists() and data.stat().st_size > valid:
            logger.info("%s: a tile cut short by the interruption is dropped", data)
            os.truncate(data, valid)
        self._fh = data.open("ab")

    def __len__(self) -> int:
        """Number of tiles found on disk when the store was opened."""
        return len(self._done)

    def has(self, tile: np.ndarray, n: int, band: int = 0) -> bool:
        """Whether ``tile`` (of ``band``) is stored with ``n`` points."""
        found = self._done.get((int(band), int(tile[0]), int(tile[1])))
        return found is not None and found[1] == n

    def load(self, tile: np.ndarray, n: int, band: int = 0) -> tuple[np.ndarray, np.ndarray] | None:
        """The stored ``(mean, var)`` of ``tile`` (of ``band``) if it holds ``n`` points."""
        found = self._done.get((int(band), int(tile[0]), int(tile[1])))
        if found is None or found[1] != n:
            return None
        offset, _ = found
        self._fh.flush()
        values = np.fromfile(self.folder / TILES_FILE, dtype="<f8", count=2 * n, offset=offset)
        return values[:n].astype(float), values[n:].astype(float)

    def save(self, tile: np.ndarray, mean: np.ndarray, var: np.ndarray, band: int = 0) -> None:
        """Append a finished tile and hand it to the operating system."""
        payload = np.concatenate([mean, var]).astype("<f8").tobytes()
        crc = zlib.crc32(payload)
        head = _RECORD.pack(_MAGIC, int(band), int(tile[0]), int(tile[1]), len(mean), crc)
        self._fh.write(head + payload)
        self._fh.flush()

    def close(self) -> None:
        """Close the tile file (the tiles stay)."""
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> TileStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def remove(self) -> None:
        """Remove the tiles and ``tiles.json`` (and the folder, if nothing else is in it)."""
        self.close()
        remove_tiles(self.folder)


def stored_tiles(folder: str | Path) -> int:
    """Number of intact tiles in a store's folder (for messages and tests)."""
    return len(_read_records(Path(folder) / TILES_FILE)[0])


def remove_tiles(folder: str | Path) -> None:
    """Remove a tile store's files from ``folder`` (and the folder, if nothing else is in it)."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    (folder / TILES_FILE).unlink(missing_ok=True)
    (folder / META_FILE).unlink(missing_ok=True)
    remove_stale(folder)
    try:
        folder.rmdir()
    except OSError:
        pass


def model_digest(model: Any) -> str:
    """A digest of a fitted model's pickle: tiles of equal digests are equal."""
    return hashlib.sha256(pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL)).hexdigest()


def grid_key(digest: str, bounds: Sequence[float], resolution: float, band_rows: int) -> str:
    """The key of a grid query: the model's digest, the bounds, the resolution and the rows of
    cells per band."""
    text = json.dumps([digest, [float(b) for b in bounds], float(resolution), int(band_rows)])
    return hashlib.sha256(text.encode()).hexdigest()
