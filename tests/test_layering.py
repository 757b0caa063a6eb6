"""The parts import one way only (docs/design.md §1): the model at the bottom, then the
reference, the expectation that wraps it, the judge, running, grading, and the command
line on top; adapters see the model, never the reference.

Every ``import`` statement of the package's source is read with :mod:`ast` (those inside
functions too), so a lazy import cannot hide a dependency."""

from __future__ import annotations

import ast
from importlib.resources import files
from pathlib import Path

import pytest

#: Which parts each part may import (besides itself and the shared helpers).
SHARED = {"renderconf.errors", "renderconf.text"}
ALLOWED: dict[str, set[str]] = {
    "renderconf.model": set(),
    "renderconf.reference_impl": {"renderconf.model"},
    "renderconf.expectation": {"renderconf.model", "renderconf.reference_impl"},
    "renderconf.judge": {"renderconf.model"},
    # known mistakes are variants of the reference, judged like any frame; the runner
    # hands diagnosis a run's results and reads its findings back; mistaken references
    # are kept in the store of frames the correct ones are kept in
    "renderconf.diagnosis": {"renderconf.model", "renderconf.reference_impl",
                             "renderconf.expectation", "renderconf.judge",
                             "renderconf.running.results", "renderconf.running.processes",
                             "renderconf.running.reference_store", "renderconf.imageio"},
    # an external program's renderer file and its sandbox are what the external adapter runs
    "renderconf.adapters": {"renderconf.model", "renderconf.imageio",
                            "renderconf.running.sandbox", "renderconf.running.renderers"},
}
#: What lies above a part and so must never be imported by it.
ABOVE: dict[str, set[str]] = {
    "renderconf.running": {"renderconf.grading", "renderconf.cli", "renderconf.grade_cli",
                           "renderconf.pytest_plugin"},
    "renderconf.grading": {"renderconf.cli", "renderconf.grade_cli",
                           "renderconf.pytest_plugin"},
    "renderconf.reports": {"renderconf.running.runner", "renderconf.grading",
                           "renderconf.cli", "renderconf.grade_cli"},
}
#: The one adapter that renders with the reference itself.
REFERENCE_ADAPTER = "renderconf.adapters.reference"


def _package_files() -> dict[str, Path]:
    """Module name → source file, for every module of the installed package."""
    out: dict[str, Path] = {}
    for top in ("renderconf", "renderconf.reference_impl", "renderconf.adapters",
                "renderconf.reports"):
        root = Path(str(files(top)))
        for path in root.rglob("*.py"):
            rel = path.relative_to(root).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            name = ".".join([top, *parts])
            if top == "renderconf" and parts and parts[0] in ("reference_impl", "adapters",
                                                               "reports", "cases"):
                continue
            out[name] = path
    return out


MODULES = _package_files()


def _imports(name: str, path: Path) -> set[str]:
    """The renderconf modules a module imports, resolved to full names."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            names = {f"{base}.{a.name}" for a in node.names}
            found.update(names)
            if not names <= set(MODULES):  # names from the module, not its submodules
                found.add(base)
    return {m for m in found if m.startswith("renderconf")}


def _within(module: str, part: str) -> bool:
    return module == part or module.startswith(part + ".")


def _part(module: str, parts: dict[str, set[str]]) -> str | None:
    return next((p for p in sorted(parts, key=len, reverse=True) if _within(module, p)),
                None)


def _existing(module: str) -> str:
    """The module itself, or the package a ``from package import name`` names."""
    while module not in MODULES and "." in module:
        module = module.rpartition(".")[0]
    return module


@pytest.mark.parametrize("name", sorted(MODULES))
def test_each_part_imports_only_what_lies_below_it(name: str) -> None:
    imported = {_existing(m) for m in _imports(name, MODULES[name])} - {"renderconf"}
    part = _part(name, ALLOWED)
    if part is not None and name != REFERENCE_ADAPTER:
        allowed = ALLOWED[part] | SHARED | {part}
        bad = sorted(m for m in imported if not any(_within(m, a) for a in allowed))
        assert not bad, f"{name} ({part}) imports {bad}; it may import only {sorted(allowed)}"
    upper = _part(name, ABOVE)
    if upper is not None:
        bad = sorted(m for m in imported if any(_within(m, a) for a in ABOVE[upper]))
        assert not bad, f"{name} imports {bad}, which lie above {upper}"


def test_no_adapter_but_reference_imports_the_reference() -> None:
    users = sorted(n for n in MODULES if n.startswith("renderconf.adapters")
                   and any(m.startswith("renderconf.reference_impl")
                           for m in _imports(n, MODULES[n])))
    assert users == [REFERENCE_ADAPTER]


def test_no_import_cycles() -> None:
    graph = {n: {_existing(m) for m in _imports(n, p)} & set(MODULES) - {n}
             for n, p in MODULES.items()}
    # a package's __init__ importing its own modules is not a cycle back up
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if n.startswith(m + ".") or m.startswith(n + "."):
                continue
            if state.get(m) == 1:
                return [*stack[stack.index(m):], m]
            if m not in state and (cycle := visit(m)):
                return cycle
        state[n] = 2
        stack.pop()
        return None

    for n in sorted(graph):
        if n not in state and (cycle := visit(n)):
            pytest.fail("import cycle: " + " → ".join(cycle))
