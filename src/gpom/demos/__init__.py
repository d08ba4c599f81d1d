"""The paper's experiments as runnable demos (``gpom demo SCENE``): one module per scene, each
with a ``run_<scene>(out, seed=, resolution=, progress=, ...) -> metrics`` that writes
``metrics.json`` and figures into ``out``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from gpom.demos.killian import run_killian
from gpom.demos.rooms3d import run_rooms3d
from gpom.demos.semantic import run_semantic
from gpom.demos.street import run_street, run_town
from gpom.demos.two_platform import run_two_platform
from gpom.errors import InputError

__all__ = [
    "SCENES",
    "run_demo",
    "run_killian",
    "run_rooms3d",
    "run_semantic",
    "run_street",
    "run_town",
    "run_two_platform",
]

SCENES: dict[str, Callable[..., dict]] = {
    "street": run_street,
    "town": run_town,
    "two-platform": run_two_platform,
    "killian": run_killian,
    "3d": run_rooms3d,
    "semantic": run_semantic,
}


def run_demo(scene: str, out: Path, **kwargs) -> dict:
    """Run the demo ``scene`` writing into ``out`` (created if needed)."""
    if scene not in SCENES:
        raise InputError(f"scene: unknown {scene!r}; choose one of {', '.join(SCENES)}")
    out.mkdir(parents=True, exist_ok=True)
    return SCENES[scene](out, **kwargs)
