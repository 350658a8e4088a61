"""The layout of ``src/hetmarl`` as docs/architecture.md draws it: floors, imports running down only,
no import circle, short modules, one simulator adapter.

The import graph is read from the source (every ``import`` statement, at module level or inside a
function), so a late import that runs back up is caught as surely as a top-level one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import hetmarl

ROOT = Path(hetmarl.__file__).parent

# Floor of each module, by longest matching prefix; a module imports only from its floor or below.
FLOORS = {
    "hetmarl": 0,  # the package's own __init__ (imports nothing)
    "hetmarl.errors": 1,
    "hetmarl.config": 1,
    "hetmarl.config_text": 1,
    "hetmarl.threads": 2,
    "hetmarl.machine": 2,
    "hetmarl.envs": 2,
    "hetmarl.models": 2,
    "hetmarl.ppo": 2,
    "hetmarl.checkpoint": 2,
    "hetmarl.logger": 2,
    "hetmarl.curriculum": 2,
    "hetmarl.presets": 3,
    "hetmarl.rundir": 3,
    "hetmarl.collection": 3,
    "hetmarl.collection_worker": 3,
    "hetmarl.train": 4,
    "hetmarl.evaluate": 4,
    "hetmarl.render": 4,
    "hetmarl.analysis": 5,
    "hetmarl.deploy": 5,
    "hetmarl.plots": 5,
    "hetmarl.sweeps": 6,
    "hetmarl.paper": 6,
    "hetmarl.cli": 7,
    "hetmarl.__main__": 8,
}
MAX_LINES = 400


def module_name(path: Path) -> str:
    parts = ["hetmarl", *path.relative_to(ROOT).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def floor_of(module: str) -> int:
    prefix = max((k for k in FLOORS if module == k or module.startswith(k + ".")), key=len)
    return FLOORS[prefix]


def imported_modules(module: str) -> set[str]:
    """Every hetmarl module that ``module`` imports anywhere in its source."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "hetmarl"}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative import
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            if base.split(".")[0] != "hetmarl":
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in MODULES else base)
    found.discard(module)
    return found


GRAPH = {m: imported_modules(m) for m in MODULES}


def test_every_module_has_a_floor():
    assert all(floor_of(m) >= 0 for m in MODULES)
    assert floor_of("hetmarl.analysis.verdicts") == 5 and floor_of("hetmarl.cli.study") == 7


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_run_down_the_floors_only(module):
    up = sorted(t for t in GRAPH[module] if floor_of(t) > floor_of(module))
    assert not up, f"{module} (floor {floor_of(module)}) imports from higher floors: {up}"


def test_config_is_the_ground_floor():
    assert GRAPH["hetmarl.config"] <= {"hetmarl.errors"}
    assert GRAPH["hetmarl.errors"] == set()


def test_there_is_no_import_circle():
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for t in sorted(GRAPH.get(m, ())):
            if state.get(t) == 1:
                circle = path[path.index(t) :] + [t]
                pytest.fail("import circle: " + " -> ".join(circle))
            if t not in state:
                visit(t)
        path.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m)


def test_the_graph_sees_late_imports():
    # cli.running imports train inside its handler: the walk must find it, or the checks above mean little.
    assert "hetmarl.train" in GRAPH["hetmarl.cli.running"]
    assert "hetmarl.presets" in GRAPH["hetmarl.cli.running"]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_are_short_enough_to_read_in_one_sitting(module):
    lines = len(MODULES[module].read_text().splitlines())
    assert lines < MAX_LINES, f"{module} has {lines} lines"


def test_only_envs_imports_the_simulator():
    importers = set()
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                continue
            if any(n.split(".")[0] == "vmas" for n in names):
                importers.add(module)
    assert importers and all(m.startswith("hetmarl.envs") for m in importers), sorted(importers)
