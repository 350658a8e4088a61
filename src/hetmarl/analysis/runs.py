"""The runs an analysis compares: their configs and the one scenario they must share."""

from __future__ import annotations

from pathlib import Path

from hetmarl.config import Config
from hetmarl.errors import HetmarlError
from hetmarl.rundir import RunDir


def run_config(run_dir: str | Path) -> Config:
    """A run's config.yaml, without loading a checkpoint (training curves need no model)."""
    return RunDir(run_dir).config


def common_scenario(run_dirs, configs: list[Config]) -> str:
    """The one scenario all runs share; comparing teams across scenarios means nothing."""
    if not configs:
        raise HetmarlError("give at least one RUN_DIR")
    first = configs[0].env.scenario
    for run_dir, cfg in zip(run_dirs, configs):
        if cfg.env.scenario != first:
            raise HetmarlError(
                f"runs mix scenarios: {str(run_dirs[0])!r} is {first} but {str(run_dir)!r} is {cfg.env.scenario}; give runs of one scenario"
            )
    return first
