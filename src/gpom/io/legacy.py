"""Reading what earlier gpom versions wrote: their pickled models name classes by the module
paths of the flat layout gpom had before its layers (``gpom.mapper.GPOccupancyMap``, now
:class:`gpom.core.mapper.GPOccupancyMap`). The one table of those moves, and the unpickler that
follows it (:func:`legacy_loads`, used by :func:`gpom.io.model.load_model` with
``allow_pickle=True``)."""

from __future__ import annotations

import io
import pickle
from typing import Any

__all__ = ["MOVED_MODULES", "MOVED_NAMES", "legacy_loads"]

#: Modules of the flat layout and where their contents live now.
MOVED_MODULES = {
    "gpom.geometry": "gpom.core.geometry",
    "gpom.scan": "gpom.core.scan",
    "gpom.uncertainty": "gpom.core.uncertainty",
    "gpom.training": "gpom.core.training",
    "gpom.gp": "gpom.core.gp",
    "gpom.classifier": "gpom.core.classifier",
    "gpom.tiling": "gpom.core.tiling",
    "gpom.quadtree": "gpom.core.quadtree",
    "gpom.map_state": "gpom.core.map_state",
    "gpom.mapper": "gpom.core.mapper",
    "gpom.grid": "gpom.core.grid",
    "gpom.baseline": "gpom.baselines.log_odds",
    "gpom.octomap_baseline": "gpom.baselines.octomap",
    "gpom.bgk_baseline": "gpom.baselines.bgk",
    "gpom.evaluation": "gpom.evaluation.metrics",
    "gpom.tile_query": "gpom.parallel.tile_query",
    "gpom.tile_store": "gpom.parallel.tile_store",
    "gpom.backends": "gpom.parallel.backends",
    "gpom.datasets": "gpom.io.datasets",
}

#: Names that left their module in the move: ``(old module, name) -> new module``.
MOVED_NAMES = {
    ("gpom.evaluation", "HeldOutPoints"): "gpom.core.held_out",
    ("gpom.replay", "LocalWindow"): "gpom.core.window",
    ("gpom.replay", "Frame"): "gpom.core.grid",
}


class _LegacyUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        moved = MOVED_NAMES.get((module, name)) or MOVED_MODULES.get(module, module)
        return super().find_class(moved, name)


def legacy_loads(raw: bytes) -> Any:
    """``pickle.loads`` of a pickle written by an earlier gpom, its classes found where they
    live now. Unpickling runs code chosen by whoever wrote the file: only for files you trust."""
    return _LegacyUnpickler(io.BytesIO(raw)).load()
