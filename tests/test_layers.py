"""gpom's layers: every module imports only from its own layer and the layers it builds on
(``docs/architecture.md``, "Layers"), no import cycles anywhere, and no private name taken from
another module. Imports are read from the source with ``ast``: at module level, inside functions
and under ``if TYPE_CHECKING:`` alike."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
ARCHITECTURE = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"

#: Bottom to top: (layer, its modules and packages, the layers it builds on). A layer may import
#: from itself and from every layer it builds on, directly or through them.
LAYERS: list[tuple[str, tuple[str, ...], tuple[str, ...]]] = [
    ("base", ("gpom.errors", "gpom.version", "gpom.utils"), ()),
    ("kernels", ("gpom.kernels",), ("base",)),
    ("core", ("gpom.core",), ("kernels",)),
    ("baselines", ("gpom.baselines",), ("core",)),
    ("sim", ("gpom.sim",), ("core",)),
    ("plotting", ("gpom.plotting",), ("base",)),
    ("io", ("gpom.io",), ("baselines", "plotting")),
    ("poses", ("gpom.poses",), ("io",)),
    ("parallel", ("gpom.parallel",), ("io",)),
    ("config", ("gpom.config",), ("poses",)),
    ("evaluation", ("gpom.evaluation",), ("config", "parallel", "sim")),
    ("pipeline", ("gpom.pipeline",), ("evaluation",)),
    ("replay", ("gpom.replay",), ("pipeline",)),
    ("explore", ("gpom.explore",), ("evaluation",)),
    ("demos", ("gpom.demos",), ("pipeline",)),
    ("bench", ("gpom.bench",), ("demos", "replay", "explore")),
    ("cli", ("gpom.cli", "gpom.__main__"), ("bench",)),
    ("api", ("gpom",), ("core",)),  # gpom/__init__.py: the public names; no module imports it
]


def _allowed() -> dict[str, set[str]]:
    """Each layer's importable layers: itself and the closure of those it builds on."""
    order = [name for name, _, _ in LAYERS]
    direct = {name: set(below) for name, _, below in LAYERS}
    allowed: dict[str, set[str]] = {}
    for name in order:
        assert all(order.index(b) < order.index(name) for b in direct[name]), name
        allowed[name] = {name}.union(*(allowed[b] for b in direct[name]))
    return allowed


def layer_of(module: str) -> str:
    """The layer of ``module``: its longest listed prefix."""
    best, length = None, -1
    for name, prefixes, _ in LAYERS:
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > length:
                best, length = name, len(p)
    if best is None:
        raise AssertionError(f"{module}: in no layer of tests/test_layers.py's LAYERS")
    return best


def package_sources(root: Path = SRC) -> dict[str, tuple[str, bool]]:
    """``module name -> (source, is a package)`` of every module under ``root/gpom``."""
    out = {}
    for path in sorted((root / "gpom").rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        package = parts[-1] == "__init__"
        if package:
            parts = parts[:-1]
        out[".".join(parts)] = (path.read_text(), package)
    return out


def imports(sources: dict[str, tuple[str, bool]]) -> list[tuple[str, str, str | None, int]]:
    """Every import of a gpom module: ``(importer, imported module, name or None, line)``; a
    ``from M import N`` of a submodule ``M.N`` counts as an import of ``M.N``."""
    found = []
    for module, (source, package) in sources.items():
        here = module.split(".") if package else module.split(".")[:-1]
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.Import):
                found += [(module, a.name, None, node.lineno) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = here[: len(here) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    if sub in sources:
                        found.append((module, sub, None, node.lineno))
                    else:
                        found.append((module, target, a.name, node.lineno))
    return [f for f in found if f[1] == "gpom" or f[1].startswith("gpom.")]


def _known(module: str, sources) -> str:
    """``module``, or the nearest enclosing module that exists (``gpom.x.attr`` -> ``gpom.x``)."""
    while module not in sources and "." in module:
        module = module.rsplit(".", 1)[0]
    return module


def violations(sources: dict[str, tuple[str, bool]]) -> list[str]:
    """What breaks the rules, one line each."""
    allowed = _allowed()
    out, edges = [], {m: set() for m in sources}
    for importer, target, name, line in imports(sources):
        target = _known(target, sources)
        where = f"{importer} (line {line})"
        if target == importer:
            continue
        edges[importer].add(target)
        if target == "gpom":
            what = f"gpom.{name}" if name else "gpom"
            out.append(f"{where} imports {what}: the package root (import the module itself)")
            continue
        mine, theirs = layer_of(importer), layer_of(target)
        if theirs not in allowed[mine]:
            out.append(f"{where} imports {target}: layer {mine} may not import layer {theirs}")
        if name is not None and name.startswith("_") and not name.startswith("__"):
            out.append(f"{where} imports the private name {name} of {target}")
        private = [p for p in target.split(".") if p.startswith("_") and not p.startswith("__")]
        if private:
            parent = target[: target.index("." + private[0])]
            if not (importer == parent or importer.startswith(parent + ".")):
                out.append(f"{where} imports {target}, private to {parent}")
    out += [f"import cycle: {' -> '.join(c)}" for c in _cycles(edges)]
    return out


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


@pytest.fixture(scope="module")
def sources():
    return package_sources()


def test_every_module_is_in_a_layer(sources):
    for module in sources:
        layer_of(module)


def test_the_package_keeps_its_layers(sources):
    assert violations(sources) == []


def _planted(sources, module: str, line: str):
    text, package = sources[module]
    return {**sources, module: (text + "\n" + line + "\n", package)}


def test_an_upward_import_is_caught(sources):
    planted = _planted(sources, "gpom.core.scan", "def f():\n    from gpom.pipeline import map_log")
    found = violations(planted)
    assert any(
        "gpom.core.scan" in v
        and "gpom.pipeline" in v
        and "layer core may not import layer pipeline" in v
        for v in found
    ), found


def test_an_import_across_layers_is_caught(sources):
    # explore and pipeline are both above evaluation, but explore does not build on pipeline
    planted = _planted(sources, "gpom.explore.gain", "import gpom.pipeline")
    assert any("layer explore may not import layer pipeline" in v for v in violations(planted))


def test_a_type_checking_import_counts(sources):
    line = (
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from gpom.sim.worlds import World"
    )
    planted = _planted(sources, "gpom.core.training", line)
    assert any("layer core may not import layer sim" in v for v in violations(planted))


def test_a_cycle_is_caught_within_a_layer(sources):
    planted = _planted(sources, "gpom.core.geometry", "import gpom.core.mapper")
    found = [v for v in violations(planted) if v.startswith("import cycle")]
    assert found and "gpom.core.geometry" in found[0] and "gpom.core.mapper" in found[0]


def test_private_names_and_modules_stay_home(sources):
    planted = _planted(sources, "gpom.io.ply", "from gpom.core.mapper import _tile_code")
    planted = _planted(planted, "gpom.bench.measure", "from gpom.kernels import _arcsine")
    found = violations(planted)
    assert any("private name _tile_code" in v for v in found), found
    assert any("gpom.kernels._arcsine, private to gpom.kernels" in v for v in found), found


def test_the_package_root_is_not_imported(sources):
    planted = _planted(sources, "gpom.io.ply", "from gpom import __version__")
    assert any("the package root" in v for v in violations(planted))


def test_the_architecture_page_shows_these_layers():
    """docs/architecture.md's layer table lists the same layers, modules and foundations."""
    text = ARCHITECTURE.read_text()
    section = text[text.index("## Layers") :]
    rows = {}
    for line in section.splitlines()[1:]:
        if line.startswith("## "):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and not set(cells[0]) <= {"-"} and cells[0] != "layer":
            rows[cells[0]] = (
                tuple(re.findall(r"`(gpom[\w.]*)`", cells[1])),
                tuple(re.findall(r"\b(\w+)\b", cells[2])) if cells[2] != "-" else (),
            )
    assert rows == {name: (prefixes, below) for name, prefixes, below in LAYERS}
