"""The manual: ``mkdocs build --strict`` passes (no broken link or anchor, every page in the
nav, no docstring the API reference cannot read), every public name has its entry in the API
reference, and the README's links into the manual lead somewhere."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# modules whose __all__ the API reference documents, name by name
PUBLIC = (
    "gpom",
    "gpom.io",
    "gpom.explore",
    "gpom.config",
    "gpom.pipeline",
    "gpom.evaluation",
    "gpom.baselines",
    "gpom.poses",
)


def _no_manual() -> bool:
    return not (ROOT / "mkdocs.yml").is_file()


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    if _no_manual():
        pytest.skip("no mkdocs.yml next to the tests (installed package)")
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    pytest.importorskip("material")
    out = tmp_path_factory.mktemp("site")
    env = {"NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT / "src")}
    import os

    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", "mkdocs.yml", "-d", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def test_the_manual_builds_strictly(site):
    assert (site / "index.html").is_file()
    assert (site / "guide" / "options" / "index.html").is_file()


def test_every_public_name_is_in_the_api_reference(site):
    ids = set()
    for page in (site / "api").rglob("*.html"):
        ids |= set(re.findall(r'id="(gpom[\w.]*)"', page.read_text()))
    missing = []
    for name in PUBLIC:
        module = importlib.import_module(name)
        for member in module.__all__:
            if member.startswith("__"):
                continue
            obj = getattr(module, member)
            where = {f"{name}.{member}"}
            if hasattr(obj, "__qualname__") and hasattr(obj, "__module__"):
                where.add(f"{obj.__module__}.{obj.__qualname__}")  # documented where defined
            if not where & ids:
                missing.append(f"{name}.{member}")
    assert not missing, f"not in the API reference: {missing}"


def test_the_readme_links_into_the_manual():
    readme = ROOT / "README.md"
    if not readme.is_file() or _no_manual():
        pytest.skip("no README and manual next to the tests (installed package)")
    targets = re.findall(r"\]\(((?:docs|examples|benchmarks)/[^)#\s]+)", readme.read_text())
    assert targets, "the README links into the manual"
    missing = [t for t in targets if not (ROOT / t).exists()]
    assert not missing, missing
