"""Analyses of trained runs behind the paper's evidence (§6, §7): vector fields, noise sweeps,
deployments, training budgets, and the verdicts that judge the paper's claims on them.

Each analysis is a library function returning plain data (for ``hetmarl reproduce`` and tests);
``hetmarl.plots`` draws them and ``hetmarl.cli.study`` wires them to the command line. Nothing
here draws: plots sit above the analyses.
"""

from __future__ import annotations

from hetmarl.analysis.noise_sweep import NoiseSweep, noise_sweep, normalise, parse_levels
from hetmarl.analysis.references import LightAgentOnly, random_team_reward, reference_reward, reference_team
from hetmarl.analysis.runs import common_scenario, run_config
from hetmarl.analysis.vector_field import VectorField, asymmetry, vector_field, vector_fields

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
