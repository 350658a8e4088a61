"""Reference teams that fix a scale independent of the models compared: random and scripted.

Fig. 5's normalised reward maps a uniform-random team to 0 and a scripted team to 1, both played
noise-free on the very episodes ``hetmarl.evaluate`` plays (same seeds, hence the same initial
states, masses and spawns). A scale set by the compared runs themselves (the best of them = 1)
would move with every training and call two mediocre teams "1 at noise 0"; the authors' script
used one fixed map for both models for the same reason.

Scripted references: het_mass — only the light agent pushes (its optimum, §6.2); give_way and
give_way_paper — the scripted give-way controller of ``hetmarl.envs.scripted``. Both are played
with their mean action (a script has no exploration to sample).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import torch

from hetmarl.config import EnvConfig
from hetmarl.evaluate import EVAL_SEED


class LightAgentOnly(torch.nn.Module):
    """het_mass script: the light agent (index 1) pushes at full force, the heavy one rests."""

    def forward(self, obs):
        mean = torch.zeros(*obs.shape[:-1], 2, device=obs.device)
        mean[..., 1, 0] = 1.0
        return mean, torch.zeros_like(mean), torch.zeros(obs.shape[:-1], device=obs.device)


class RandomTeam(torch.nn.Module):
    """Uniform random actions over the whole normalised range [-1, 1], ignoring the observation."""

    def __init__(self, act_dim: int, generator: torch.Generator):
        super().__init__()
        self.act_dim, self.generator = act_dim, generator

    def forward(self, obs: torch.Tensor):
        shape = (*obs.shape[:-1], self.act_dim)
        # Returned as the "mean" so that ``collect(deterministic=True)`` plays it as the action.
        action = 2 * torch.rand(shape, generator=self.generator, device=obs.device) - 1
        return action, torch.zeros_like(action), torch.zeros(shape[:-1], device=obs.device)


def _give_way_script() -> Callable | None:
    # HOOK: the scripted give-way controller lives in hetmarl.envs.scripted (another module's
    # work). Until it exists, give_way has no script and noise sweeps fall back to the
    # best-noise-free-run map, which they say in the CSV and the report.
    try:
        from hetmarl.envs.scripted import scripted_give_way
    except ImportError:
        return None
    return scripted_give_way


def reference_team(scenario: str) -> tuple[Callable, str] | None:
    """``(model_for(env) -> nn.Module, description)`` of the scenario's script, or None."""
    if scenario == "het_mass":
        return (lambda env: LightAgentOnly()), "script: only the light agent pushes"
    if scenario in ("give_way", "give_way_paper"):
        script = _give_way_script()
        if script is not None:
            return script, "script: scripted give-way controller (hetmarl.envs.scripted)"
    return None


def _returns(env_cfg: EnvConfig, model_for, episodes: int, seed: int, device: str) -> tuple[float, float]:
    from hetmarl.evaluate import play

    # Noise-free: the scale is what the team does on the task, not under noise.
    stats = play(dataclasses.replace(env_cfg, obs_noise=0.0, vel_noise=0.0), model_for, episodes, seed, True, device)
    summary = stats.summary()
    return summary.reward_mean, summary.reward_std


def random_team_reward(env_cfg: EnvConfig, episodes: int, seed: int = EVAL_SEED, device: str = "cpu") -> tuple[float, float]:
    """(mean, std) per-agent episode return of a random team on the episodes ``evaluate`` plays."""
    generator = torch.Generator(device=device).manual_seed(seed)
    return _returns(env_cfg, lambda env: RandomTeam(env.act_dim, generator), episodes, seed, device)


def reference_reward(env_cfg: EnvConfig, episodes: int, seed: int = EVAL_SEED, device: str = "cpu") -> tuple[float, str] | None:
    """(mean per-agent episode return, description) of the scenario's script, or None without one."""
    ref = reference_team(env_cfg.scenario)
    if ref is None:
        return None
    model_for, description = ref
    return _returns(env_cfg, model_for, episodes, seed, device)[0], description
