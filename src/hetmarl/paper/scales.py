"""Scales of ``hetmarl reproduce`` as data: ``paper/scales/{smoke,quick,cpu,paper}.yaml``.

A scale says how long each scenario trains, with how many seeds, and how much each analysis
evaluates. The built-in files are meant to be read and copied: ``--scale FILE.yaml`` runs a
user's own. Iterations a scale does not state come from the preset's budget for the scenario
(for ``fast``, the scenario's registry entry), so each budget has one owner.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hetmarl.config_text import load_yaml
from hetmarl.errors import HetmarlError
from hetmarl.paper.settings import SCALE_NAMES
from hetmarl.presets import PRESETS

SCALES = SCALE_NAMES
SCALE_DIR = Path(__file__).parent / "scales"
KEYS = (
    "description",
    "preset",
    "judged",
    "set",
    "scenarios",
    "training_noise",
    "noise_levels",
    "episodes",
    "deploy_runs",
    "deploy_seconds",
)
SCENARIO_KEYS = ("iterations", "seeds", "set")


@dataclass(frozen=True)
class ScenarioPlan:
    seeds: list[int] = field(default_factory=lambda: [0])
    iterations: int | None = None
    """None: the preset's budget for the scenario."""
    set: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Scale:
    name: str
    description: str
    preset: str
    judged: bool
    """False: the claims are not judged (smoke: its numbers mean nothing)."""
    set: dict[str, Any]
    scenarios: dict[str, ScenarioPlan]
    training_noise: list[float]
    noise_levels: tuple[float, float, int]
    episodes: int
    deploy_runs: int
    deploy_seconds: float
    source: str
    """Where it came from: ``hetmarl/paper/scales/NAME.yaml`` or the user's file."""

    def plan(self, scenario: str) -> ScenarioPlan:
        return self.scenarios.get(scenario, ScenarioPlan())

    def overrides(self, scenario: str) -> dict[str, Any]:
        """Config keys for one training of ``scenario`` at this scale."""
        plan = self.plan(scenario)
        keys = dict(self.set)
        if plan.iterations is not None:
            keys["train.iterations"] = plan.iterations
        return {**keys, **plan.set}


def load_scale(name_or_file: str | Path) -> Scale:
    """A built-in scale by name, or a scale YAML file; a bad value is one HetmarlError line."""
    text = str(name_or_file)
    if text in SCALES:
        path, name, source = SCALE_DIR / f"{text}.yaml", text, f"hetmarl/paper/scales/{text}.yaml"
    elif text.endswith((".yaml", ".yml")):
        path, name, source = Path(text), Path(text).stem, text
    else:
        raise HetmarlError(f"--scale {text!r} is not valid; choose one of: {', '.join(SCALES)}, or give a scale FILE.yaml")
    data = load_yaml(path, "scale file")
    where = f"scale file {source!r}"
    for key in data:
        if key not in KEYS:
            raise HetmarlError(f"{where}: unknown key {key!r}; valid keys: {', '.join(KEYS)}")
    missing = [k for k in KEYS if k not in data]
    if missing:
        raise HetmarlError(f"{where}: missing {', '.join(missing)} (copy a built-in scale: {SCALE_DIR.name}/quick.yaml)")
    if data["preset"] not in PRESETS:
        raise HetmarlError(f"{where}: preset {data['preset']!r} is not valid; choose one of: {', '.join(PRESETS)}")
    levels = data["noise_levels"]
    if not (isinstance(levels, list) and len(levels) == 3 and _number(levels[0]) and _number(levels[1]) and _count(levels[2])):
        raise HetmarlError(f"{where}: noise_levels must be [START, STOP, COUNT], got {levels!r}")
    if not (
        isinstance(data["training_noise"], list) and data["training_noise"] and all(_number(s) and s >= 0 for s in data["training_noise"])
    ):
        raise HetmarlError(f"{where}: training_noise must be a list of numbers >= 0, got {data['training_noise']!r}")
    for key in ("episodes", "deploy_runs"):
        if not _count(data[key]):
            raise HetmarlError(f"{where}: {key} must be an integer >= 1, got {data[key]!r}")
    if not (_number(data["deploy_seconds"]) and data["deploy_seconds"] > 0):
        raise HetmarlError(f"{where}: deploy_seconds must be a number > 0, got {data['deploy_seconds']!r}")
    return Scale(
        name=name,
        description=str(data["description"]),
        preset=data["preset"],
        judged=_flag(where, "judged", data["judged"]),
        set=_mapping(where, "set", data["set"]),
        scenarios={s: _plan(where, s, plan) for s, plan in _mapping(where, "scenarios", data["scenarios"]).items()},
        training_noise=[float(s) for s in data["training_noise"]],
        noise_levels=(float(levels[0]), float(levels[1]), int(levels[2])),
        episodes=data["episodes"],
        deploy_runs=data["deploy_runs"],
        deploy_seconds=float(data["deploy_seconds"]),
        source=source,
    )


def _plan(where: str, scenario: str, data: Any) -> ScenarioPlan:
    data = _mapping(where, f"scenarios.{scenario}", data)
    for key in data:
        if key not in SCENARIO_KEYS:
            raise HetmarlError(f"{where}: scenarios.{scenario}: unknown key {key!r}; valid keys: {', '.join(SCENARIO_KEYS)}")
    seeds = data.get("seeds", [0])
    if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise HetmarlError(f"{where}: scenarios.{scenario}.seeds must be a list of integers >= 0, got {seeds!r}")
    iterations = data.get("iterations")
    if iterations is not None and not _count(iterations):
        raise HetmarlError(f"{where}: scenarios.{scenario}.iterations must be an integer >= 1, got {iterations!r}")
    return ScenarioPlan(seeds=seeds, iterations=iterations, set=_mapping(where, f"scenarios.{scenario}.set", data.get("set", {})))


def _mapping(where: str, key: str, value: Any) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise HetmarlError(f"{where}: {key} must be a mapping, got {value!r}")
    return value


def _flag(where: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise HetmarlError(f"{where}: {key} must be true or false, got {value!r}")
    return value


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1
