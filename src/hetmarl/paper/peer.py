"""The peer's result on a report's tasks: what ``benchmarks/vs_peer.py`` measured beside hetmarl.

A claim whose premise fails (the team never solved the task) cannot tell a hard task from a weak
trainer. When a side-by-side run of the same scenario is on disk (``OUT/vs_peer/SCENARIO-*``, as
``vs_peer.py --out`` wrote it: ``curves.csv`` with both sides' per-iteration returns), the report
shows both sides' last returns and success, so a reader sees which of the two is at fault.

A comparison may have been trained with other settings than the report's runs (another penalty,
model width or batch). ``vs_peer.py`` records its own in ``settings.json`` (``settings_of``), and
the report's line names every one that differs, or says that they are not recorded. A
settings.json that predates a compared key reads as ``rundir.ADDED_LATER`` says such runs trained.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hetmarl.config import Config
from hetmarl.rundir import ADDED_LATER

LAST = 5
"""Iterations averaged for a side's final return: one batch's return is noisy."""


SETTINGS = "settings.json"
COMPARED = (
    "env.max_steps",
    "env.obs_noise",
    "env.pos_node_feature",
    "model.hidden",
    "model.activation",
    "model.distribution",
    "model.value_norm",
    "model.critic",
    "model.policy_init_gain",
    "ppo.batch_size",
    "ppo.minibatch_size",
    "ppo.epochs",
    "ppo.lr",
    "ppo.entropy_coeff",
    "ppo.time_limit",
)
"""The settings, besides the scenario's kwargs, that make two trainings of one scenario the same task
and trainer budget."""


def settings_of(cfg: Config) -> dict[str, Any]:
    """A resolved config's compared settings as dotted keys, each kwarg as ``env.kwargs.NAME``."""
    found: dict[str, Any] = {f"env.kwargs.{name}": value for name, value in sorted(cfg.env.kwargs.items())}
    for key in COMPARED:
        section, name = key.split(".")
        found[key] = getattr(getattr(cfg, section), name)
    return found


def differences(recorded: dict[str, Any], cfg: Config) -> list[str]:
    """``KEY VALUE (this report's runs: VALUE)`` for every setting in which a recorded comparison
    and a report's run differ."""
    ours = json.loads(json.dumps(settings_of(cfg)))  # as settings.json holds them: lists, not tuples
    # A settings.json written before a key was compared trained as a config.yaml without it reads.
    recorded = {**{f"{s}.{k}": v for (s, k), v in ADDED_LATER.items() if f"{s}.{k}" in COMPARED}, **recorded}

    def shown(key: str, settings: dict[str, Any]) -> str:
        value = settings.get(key, "unset")
        return value if isinstance(value, str) else json.dumps(value)

    keys = sorted(set(recorded) | set(ours))
    return [f"{k} {shown(k, recorded)} (this report's runs: {shown(k, ours)})" for k in keys if shown(k, recorded) != shown(k, ours)]


@dataclass(frozen=True)
class SideBySide:
    """Both sides of one ``vs_peer.py`` comparison, at the last iteration both reached."""

    name: str
    seeds: int
    iterations: int
    frames: int
    returns: dict[str, float]
    """``{"hetmarl" | "peer": mean return per agent over the last LAST iterations and the seeds}``."""
    success: dict[str, float]
    """Same, of the success rate (NaN where the scenario has none)."""
    settings: dict[str, Any] | None
    """Its ``settings.json`` (None: not recorded)."""


def read_side_by_side(folder: Path) -> SideBySide | None:
    """The comparison in ``folder`` (None: no readable curves.csv)."""
    try:
        with (folder / "curves.csv").open() as f:
            rows = list(csv.DictReader(f))
    except (OSError, csv.Error):
        return None
    curves: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        curves.setdefault((row["side"], row["seed"]), []).append(row)
    if not rows or {side for side, _ in curves} != {"hetmarl", "peer"}:
        return None
    n = min(len(c) for c in curves.values())

    def last(side: str, field: str) -> float:
        values = [float(r[field]) for (s, _), c in curves.items() if s == side for r in c[n - LAST if n > LAST else 0 : n]]
        kept = [v for v in values if not math.isnan(v)]
        return sum(kept) / len(kept) if kept else math.nan

    frames = int(float(next(iter(curves.values()))[n - 1]["frames"]))
    seeds = len({seed for _, seed in curves})
    sides = ("hetmarl", "peer")
    try:
        settings = json.loads((folder / SETTINGS).read_text())
    except (OSError, ValueError):
        settings = None
    returns, success = {s: last(s, "reward_mean") for s in sides}, {s: last(s, "success") for s in sides}
    return SideBySide(folder.name, seeds, n, frames, returns, success, settings)


def peer_lines(out_root: Path, runs: dict[str, Config]) -> list[str]:
    """One line per comparison of a report's scenarios found under ``out_root/vs_peer``; ``runs``
    maps each scenario to the config of one of the report's runs on it."""
    lines = []
    for scenario, cfg in runs.items():
        for folder in sorted((out_root / "vs_peer").glob(f"{scenario}-*")):
            found = read_side_by_side(folder)
            if found is None:
                continue
            success = ""
            if not math.isnan(found.success["hetmarl"]):
                success = f"; success hetmarl {found.success['hetmarl']:.2f}, peer {found.success['peer']:.2f}"
            if found.settings is None:
                same = "its settings are not recorded"
            else:
                differ = differences(found.settings, cfg)
                same = "settings that differ: " + ", ".join(differ) if differ else "the settings of this report's runs"
            lines.append(
                f"- `{found.name}` ({found.seeds} seed{'s' * (found.seeds != 1)}, {found.iterations} iterations = "
                f"{found.frames / 1e6:.2f} M frames): return of the last {LAST} iterations hetmarl {found.returns['hetmarl']:.2f}, "
                f"BenchMARL {found.returns['peer']:.2f}{success}; {same} ([summary](../../vs_peer/{found.name}/summary.md))"
            )
    return lines
