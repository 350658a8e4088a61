"""Environments: the VMAS adapter and the scenario registry."""

from hetmarl.envs.registry import SCENARIOS, ScenarioSpec, spec_for
from hetmarl.envs.team_env import EnvSignature, TeamEnv, available_scenarios, check_scenario

__all__ = ["SCENARIOS", "EnvSignature", "ScenarioSpec", "TeamEnv", "available_scenarios", "check_scenario", "spec_for"]
