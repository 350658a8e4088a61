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
# The simulator (envs), the networks (models), the algorithm (ppo) and the training loop (training)
# are floors of their own, in that order.
FLOORS = {
    "hetmarl.errors": 1,
    "hetmarl.config": 1,
    "hetmarl.config_text": 1,
    "hetmarl.threads": 2,
    "hetmarl.machine": 2,
    "hetmarl.checkpoint": 2,
    "hetmarl.logger": 2,
    "hetmarl.curriculum": 2,
    "hetmarl.envs": 3,
    "hetmarl.models": 4,
    "hetmarl.ppo": 5,
    "hetmarl.presets": 6,
    "hetmarl.rundir": 6,
    "hetmarl.config_table": 7,
    "hetmarl.training": 7,
    "hetmarl.evaluate": 7,
    "hetmarl.render": 7,
    "hetmarl.api": 8,
    "hetmarl.analysis": 8,
    "hetmarl.deploy": 8,
    "hetmarl.calibration": 8,
    "hetmarl.plots": 8,
    "hetmarl.sweeps": 9,
    "hetmarl.paper": 9,
    "hetmarl.cli": 10,
    "hetmarl.__main__": 11,
    "hetmarl": 12,  # the package's front door (``__init__``: the public API, imported lazily)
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


def test_every_module_has_a_floor_of_its_own():
    # Only the package's __init__ may fall back on the top floor of "hetmarl".
    unplaced = [m for m in MODULES if m != "hetmarl" and not any(m == k or m.startswith(k + ".") for k in FLOORS if k != "hetmarl")]
    assert not unplaced
    assert floor_of("hetmarl.analysis.verdicts") == 8 and floor_of("hetmarl.cli.study") == 10


def test_envs_models_ppo_and_training_are_floors_in_that_order():
    floors = [floor_of(f"hetmarl.{p}") for p in ("envs", "models", "ppo", "training")]
    assert floors == sorted(set(floors))


def test_the_collectors_build_on_the_interface_and_only_the_trainer_picks_one():
    assert GRAPH["hetmarl.training.collector"].isdisjoint({"hetmarl.training.segments", "hetmarl.training.trainer"})
    assert "hetmarl.training.collector" in GRAPH["hetmarl.training.segments"]
    assert "hetmarl.training.segments" not in GRAPH["hetmarl.training.run"]


# Floor-mates that stay apart: the robots' code and the fit of the simulator to a robot's log use
# nothing of the study's analyses, nor each other; what they share lives on a lower floor.
APART = {
    "hetmarl.deploy": ("hetmarl.analysis", "hetmarl.calibration"),
    "hetmarl.calibration": ("hetmarl.analysis", "hetmarl.deploy"),
}


def within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


@pytest.mark.parametrize("package", sorted(APART))
def test_deploy_and_calibration_import_neither_analysis_nor_each_other(package):
    members = [m for m in MODULES if within(m, package)]
    assert len(members) > 1, f"{package} has no modules: the check below would pass on nothing"
    crossing = sorted(f"{m} -> {t}" for m in members for t in GRAPH[m] if any(within(t, p) for p in APART[package]))
    assert not crossing, f"{package} imports what it must not: {crossing}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_run_down_the_floors_only(module):
    # ``import hetmarl`` (for ``__version__``) runs no hetmarl import: the front door's are lazy (below).
    up = sorted(t for t in GRAPH[module] if floor_of(t) > floor_of(module) and t != "hetmarl")
    assert not up, f"{module} (floor {floor_of(module)}) imports from higher floors: {up}"


def test_the_front_door_imports_nothing_of_hetmarl_when_imported():
    # Its names come from their homes when first asked for; the imports it shows type checkers are guarded.
    tree = ast.parse(MODULES["hetmarl"].read_text())
    eager = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom)) and "hetmarl" in ast.dump(n)]
    assert not eager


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
    # cli.running imports training inside its handler: the walk must find it, or the checks above mean little.
    assert "hetmarl.training" in GRAPH["hetmarl.cli.running"]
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
