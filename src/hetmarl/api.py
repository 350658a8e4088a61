"""The Python API: build a config, train it, load a run's policy, act with it, evaluate it.

``hetmarl/__init__.py`` exports these names; the CLI is built on the same functions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, overload

import torch

from hetmarl.config import Config
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, load_run, play, policy_for
from hetmarl.ppo import EpisodeSummary
from hetmarl.ppo import distributions as D
from hetmarl.presets import resolve_config


def make_config(scenario: str, model: str = "hetgppo", preset: str = "fast", overrides: Mapping[str, Any] | None = None) -> Config:
    """The checked config of a run: ``scenario`` (``hetmarl scenarios`` lists them) trained by the
    model family ``model`` with ``preset`` (fast or paper), then ``overrides`` as dotted keys,
    e.g. ``{"train.iterations": 20, "env.kwargs.n_agents": 3}`` (README, Configuration)."""
    settings = [f"model.name={model}"] + [f"{key}={value}" for key, value in (overrides or {}).items()]
    return resolve_config(scenario, preset, overrides=settings)


class Policy:
    """A trained team's policy, loaded from a run (``load_policy``).

    ``act`` takes either a ``TeamEnv`` observation ``[E, A, obs_dim]`` and returns the actions
    ``TeamEnv.step`` takes (``[E, A, act_dim]``, normalised to [-1, 1]), or a VMAS observation
    (a list of ``[E, obs_i]``, one per agent, from ``vmas.make_env`` with the run's scenario and
    kwargs) and returns the list of ``[E, act_i]`` actions VMAS's ``step`` takes.
    """

    def __init__(self, config: Config, state: dict[str, Any], checkpoint: Path):
        self.config = config
        """The run's config: ``TeamEnv(policy.config.env, num_envs)`` builds the env it was trained on."""
        self.checkpoint = checkpoint
        self.iteration = int(state["iteration"])
        self.layout = TeamEnv(config.env, num_envs=1)
        """An env of the run's scenario, for the observation and action layout of VMAS batches."""
        self.module = policy_for(config, state, self.layout)
        """The actor-critic (``torch.nn.Module``, eval mode): ``module(obs) -> (mean, log_std, value)``."""

    @overload
    def act(self, obs: torch.Tensor, deterministic: bool = True, generator: torch.Generator | None = None) -> torch.Tensor: ...

    @overload
    def act(
        self, obs: Sequence[torch.Tensor], deterministic: bool = True, generator: torch.Generator | None = None
    ) -> list[torch.Tensor]: ...

    @torch.no_grad()
    def act(
        self, obs: torch.Tensor | Sequence[torch.Tensor], deterministic: bool = True, generator: torch.Generator | None = None
    ) -> torch.Tensor | list[torch.Tensor]:
        """The team's actions for a batch of observations, in [-1, 1] as the environment executes
        them: the policy's mean, or (``deterministic`` False) a sample drawn with ``generator``."""
        team_obs = obs if isinstance(obs, torch.Tensor) else self.layout.team_observation(list(obs))
        module = self.module.to(team_obs.device)
        mean, log_std, _ = module(team_obs)
        action = D.executed(module, mean if deterministic else D.sample(mean, log_std, generator))
        return action if isinstance(obs, torch.Tensor) else self.layout.simulator_actions(action)


def load_policy(run_dir: str | Path, checkpoint: str = "last") -> Policy:
    """The policy of the run in ``run_dir``, from its ``last`` or ``best`` checkpoint (or a file)."""
    config, state, path = load_run(run_dir, checkpoint)
    return Policy(config, state, path)


def evaluate_policy(
    policy: Policy | str | Path,
    episodes: int = 100,
    obs_noise: float = 0.0,
    deterministic: bool = True,
    seed: int = EVAL_SEED,
) -> EpisodeSummary:
    """Mean and spread of the per-agent return, and the success rate, of ``policy`` (a ``Policy``
    or a run directory) over ``episodes`` seeded episodes of its scenario, as ``hetmarl eval``
    plays them (optionally with observation noise ``obs_noise``)."""
    if episodes < 1:
        raise HetmarlError(f"episodes={episodes} is out of range; it must be >= 1")
    team = policy if isinstance(policy, Policy) else load_policy(policy)
    env_cfg = dataclasses.replace(team.config.env, obs_noise=obs_noise)
    stats = play(env_cfg, lambda env: team.module.to(env.device), episodes, seed, deterministic)
    return stats.summary()
