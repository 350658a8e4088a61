"""Analyses of trained runs behind the paper's evidence (§6, §7): vector fields, noise sweeps,
deployments, training budgets, and the verdicts that judge the paper's claims on them.

Each analysis is a library function returning plain data (for ``hetmarl reproduce`` and tests);
``hetmarl.plots`` draws them and ``hetmarl.cli_analysis`` wires them to the command line.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from hetmarl.config import Config, config_from_dict
from hetmarl.errors import HetmarlError


def run_config(run_dir: str | Path) -> Config:
    """A run's config.yaml, without loading a checkpoint (training curves need no model)."""
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise HetmarlError(f"{str(run_dir)!r} is not a run directory (no config.yaml)")
    return config_from_dict(yaml.safe_load(path.read_text()))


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


# Re-exported last: the submodules import the helpers above (inside functions, so no cycle).
from hetmarl.analysis.noise_sweep import NoiseSweep, noise_sweep, normalise, parse_levels  # noqa: E402
from hetmarl.analysis.references import LightAgentOnly, random_team_reward, reference_reward, reference_team  # noqa: E402
from hetmarl.analysis.vector_field import VectorField, asymmetry, vector_field, vector_fields  # noqa: E402

__all__ = [
    "LightAgentOnly",
    "NoiseSweep",
    "VectorField",
    "asymmetry",
    "common_scenario",
    "noise_sweep",
    "normalise",
    "parse_levels",
    "random_team_reward",
    "reference_reward",
    "reference_team",
    "run_config",
    "vector_field",
    "vector_fields",
]
