"""A sweep's specification: the YAML file, its validation, and its expansion into runs.

    name: fig7-training-noise      # default output directory: runs/sweeps/NAME
    scenario: joint_passage
    preset: fast                   # fast | paper
    set: {train.iterations: 100}   # base overrides, any config key (dotted, as for --set)
    grid:                          # the cartesian product of these
      model.name: [gppo, hetgppo]
      env.obs_noise: [0.0, 0.1, 0.2]
    seeds: [0, 1, 2]               # optional, default [0]

Every run trains in ``OUT/<run_id>/``. A run is finished when its ``result.json`` exists (written
atomically after training), so a rerun of the same sweep skips finished runs, resumes interrupted
ones from their last checkpoint and starts the others afresh: a killed sweep loses at most the
iterations since the last checkpoint of each run that was in flight.

Everything is validated before anything runs: the file's keys, every grid point through
``resolve_config`` and the scenario kwargs, and finished run directories against the sweep.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hetmarl.config import Config
from hetmarl.config_text import load_yaml, set_key
from hetmarl.errors import HetmarlError
from hetmarl.presets import PRESETS, resolve_config
from hetmarl.rundir import read_config

SWEEP_KEYS = ("name", "scenario", "preset", "set", "grid", "seeds")
RECORD_KEYS = ("runs",)
"""Keys that ``run_sweep`` adds to ``OUT/sweep.yaml`` for the record; ignored when read back."""
RESERVED = {
    "train.seed": "list seeds under seeds:",
    "env.scenario": "the sweep's scenario: applies to every run",
    "preset": "the sweep's preset: applies to every run",
}
RESULT_FILE = "result.json"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


@dataclass
class SweepSpec:
    name: str
    scenario: str
    preset: str = "fast"
    set: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list] = field(default_factory=dict)
    """Config key -> values, in file order; runs are their cartesian product (times seeds)."""
    seeds: list[int] = field(default_factory=lambda: [0])

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "scenario": self.scenario,
            "preset": self.preset,
            "set": dict(self.set),
            "grid": dict(self.grid),
            "seeds": list(self.seeds),
        }


@dataclass
class RunSpec:
    run_id: str
    """Stable and filesystem-safe, from the grid values and the seed: ``name=gppo,obs_noise=0.1,seed=0``."""
    scenario: str
    preset: str
    overrides: dict[str, Any]
    """The sweep's set, then the grid point, then train.seed: exactly what resolve_config gets."""
    params: dict[str, Any]
    """The grid point (config key -> value)."""
    seed: int

    def config(self) -> Config:
        return resolve_config(self.scenario, self.preset, overrides=self.overrides)


@dataclass
class RunOutcome:
    run: RunSpec
    status: str
    """done (trained now), skipped (finished by an earlier sweep) or failed."""
    run_dir: Path
    error: str | None = None
    """One line, for failed runs."""
    resumed: bool = False
    """Continued from a checkpoint of an interrupted earlier attempt."""
    iterations: int = 0
    frames: int = 0
    metrics: dict[str, float] = field(default_factory=dict)
    """Metrics of the last iteration."""
    wall_s: float = 0.0
    """Time this sweep spent on the run (0 for skipped ones)."""
    worker: str = ""
    """host:pid of the process that trained it."""

    @property
    def run_id(self) -> str:
        return self.run.run_id


# --------------------------------------------------------------------------- the file
def load_sweep(source: str | Path | dict) -> SweepSpec:
    """Read and check a sweep file (or the same mapping); HetmarlError names the first bad value."""
    if isinstance(source, dict):
        data, where = dict(source), "sweep"
    else:
        path = Path(source)
        where = f"sweep file {str(path)!r}"
        data = load_yaml(path, "sweep file")
    for key in data:
        if key not in SWEEP_KEYS + RECORD_KEYS:
            raise HetmarlError(f"{where}: unknown key {key!r}; valid keys: {', '.join(SWEEP_KEYS)}")
    for key in ("name", "scenario"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise HetmarlError(f"{where}: {key} must be a non-empty string, got {data.get(key)!r}")
    if not _NAME.fullmatch(data["name"]):
        raise HetmarlError(f"{where}: name {data['name']!r} must be a plain directory name (letters, digits, '.', '_', '-')")
    preset = data.get("preset", "fast")
    if preset not in PRESETS:
        raise HetmarlError(f"{where}: preset {preset!r} is not valid; choose one of: {', '.join(PRESETS)}")
    base = _mapping(where, "set", data.get("set"))
    grid = _mapping(where, "grid", data.get("grid"))
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise HetmarlError(f"{where}: grid {key!r} must be a non-empty list of values, got {values!r}")
        dupes = [v for i, v in enumerate(values) if v in values[:i]]
        if dupes:
            raise HetmarlError(f"{where}: grid {key!r} lists {dupes[0]!r} twice")
        if key in base:
            raise HetmarlError(f"{where}: {key!r} is both in set and in grid; keep it in one of them")
        _check_key(where, "grid", key, values[0])  # every value is checked by expand()
    for key, value in base.items():
        _check_key(where, "set", key, value)
    seeds = data.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise HetmarlError(f"{where}: seeds must be a non-empty list of integers >= 0 (e.g. [0, 1, 2]), got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise HetmarlError(f"{where}: seeds {seeds!r} lists a seed twice")
    return SweepSpec(data["name"], data["scenario"], preset, base, grid, list(seeds))


def _mapping(where: str, key: str, value: Any) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise HetmarlError(f"{where}: {key} must map dotted config keys (e.g. ppo.lr) to values, got {value!r}")
    return dict(value)


def _check_key(where: str, section: str, key: str, value: Any) -> None:
    if key in RESERVED:
        raise HetmarlError(f"{where}: {section} may not set {key!r}: {RESERVED[key]}")
    try:
        set_key(Config(), key, value)  # a throwaway config: set_key names the valid keys
    except HetmarlError as err:
        raise HetmarlError(f"{where}: {section}: {err}") from None


def expand(spec: SweepSpec) -> list[RunSpec]:
    """Every run of the sweep, seeds outermost (a partial sweep covers the whole grid for seed 0 first).

    Each run's config is resolved here, so a bad grid value fails before anything trains.
    """
    from hetmarl.envs import check_scenario  # late: imports VMAS

    labels = _labels(list(spec.grid))
    runs: dict[str, RunSpec] = {}
    for seed in spec.seeds:
        for values in itertools.product(*spec.grid.values()):
            params = dict(zip(spec.grid, values))
            parts = [f"{labels[k]}={_token(v)}" for k, v in params.items()] + [f"seed={seed}"]
            run_id = _shorten(",".join(parts))
            if run_id in runs:
                raise HetmarlError(f"sweep {spec.name}: grid points {runs[run_id].params} and {params} give the same run id {run_id!r}")
            # One core per run (a Ray task asks for one CPU, local workers are one per core): a
            # multi-threaded update beside other runs oversubscribes the machine many times over.
            overrides = {"train.update_threads": 1, **spec.set, **params, "train.seed": seed}
            runs[run_id] = RunSpec(run_id, spec.scenario, spec.preset, overrides, params, seed)
    checked = set()
    for run in runs.values():
        try:
            cfg = run.config()
            kwargs_key = (cfg.env.scenario, tuple(sorted(cfg.env.kwargs)))
            if kwargs_key not in checked:  # VMAS itself only warns about unknown kwargs
                check_scenario(cfg.env.scenario, cfg.env.kwargs)
                checked.add(kwargs_key)
        except HetmarlError as err:
            raise HetmarlError(f"sweep {spec.name}, run {run.run_id}: {err}") from None
    return list(runs.values())


def _labels(keys: list[str]) -> dict[str, str]:
    """The last part of each key (model.name -> name), or the whole key where two would clash."""
    short = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: _UNSAFE.sub("_", s if short.count(s) == 1 else k) for k, s in zip(keys, short)}


def _token(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    safe = _UNSAFE.sub("_", text)[:40]
    # Changed or cut values get a digest of the original, so that two values never share a token.
    return safe if safe == text else f"{safe}-{_digest(text)}"


def _shorten(run_id: str, limit: int = 200) -> str:
    return run_id if len(run_id) <= limit else f"{run_id[: limit - 9]}-{_digest(run_id)}"


def _digest(text: str) -> str:
    return hashlib.sha1(text.encode()).hexdigest()[:8]


# --------------------------------------------------------------------------- run directories
def default_out_dir(spec: SweepSpec) -> Path:
    return Path("runs") / "sweeps" / spec.name


def config_difference(run_dir: Path, cfg: Config) -> str | None:
    """The first key where run_dir/config.yaml differs from cfg (None: same config), except that
    a run with fewer ``train.iterations`` than cfg is the same run, to be extended (a longer scale,
    or a run continued in a later sitting, goes on from where it stopped), and that
    ``train.precision=auto`` is whatever the run resolved it to when it started."""
    if not (run_dir / "config.yaml").is_file():
        return "it has no config.yaml"
    try:
        theirs = _flat(read_config(run_dir / "config.yaml").to_dict())
    except HetmarlError as err:
        return f"its config.yaml is unreadable ({err})"
    ours = _flat(cfg.to_dict())
    for key in sorted(set(ours) | set(theirs)):
        if key == "train.iterations" and theirs.get(key, 0) <= ours.get(key, 0):
            continue
        if key == "train.precision" and ours.get(key) == "auto":
            continue
        if ours.get(key) != theirs.get(key):
            return f"{key} is {theirs.get(key)!r} there and {ours.get(key)!r} in the sweep"
    return None


def _flat(data: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in data.items():
        if isinstance(value, dict) and value:
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def finished_outcome(run: RunSpec, run_dir: Path) -> RunOutcome | None:
    """A skipped outcome for a finished run; None if it has not finished.

    A finished run with another config than the sweep's is refused: skipping it would report
    results the sweep did not ask for, and overwriting it would destroy them.
    """
    path = run_dir / RESULT_FILE
    if not path.is_file():
        return None
    diff = config_difference(run_dir, run.config())
    try:
        result = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        diff = diff or f"its {RESULT_FILE} is unreadable ({err})"
        result = {}
    if diff:
        raise HetmarlError(f"{run_dir} holds a finished run unlike the sweep's: {diff}; give another --out or delete that directory")
    if result.get("iterations", 0) < run.config().train.iterations:
        return None  # finished at fewer iterations than the sweep asks for: it is extended
    metrics = {k: (math.nan if v is None else v) for k, v in result.get("metrics", {}).items()}
    return RunOutcome(
        run,
        "skipped",
        run_dir,
        iterations=result.get("iterations", 0),
        frames=result.get("frames", 0),
        metrics=metrics,
        worker=result.get("worker", ""),
    )
