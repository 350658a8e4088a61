"""Collect one batch of whole episodes from a TeamEnv with the current policy.

Every iteration starts from a freshly seeded reset and runs ``env_cfg.max_steps`` steps in all
environments, so a batch holds exactly one episode per environment (plus restarts after a
termination). Starting each iteration from a seed makes a resumed run replay the uninterrupted
one exactly, without having to save the simulator's state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from hetmarl.errors import NonFiniteError
from hetmarl.ppo import distributions as D

if TYPE_CHECKING:  # a type only: the rollout needs no simulator import
    from hetmarl.envs import TeamEnv


@dataclass
class Rollout:
    """Tensors ``[T, E, A, ...]`` (``[T, E]`` for per-env flags)."""

    obs: torch.Tensor
    actions: torch.Tensor
    log_probs: torch.Tensor
    means: torch.Tensor
    log_stds: torch.Tensor
    values: torch.Tensor
    next_values: torch.Tensor
    rewards: torch.Tensor
    terminated: torch.Tensor
    episode_end: torch.Tensor

    @property
    def frames(self) -> int:
        return self.rewards.shape[0] * self.rewards.shape[1]


@dataclass
class EpisodeStats:
    returns: torch.Tensor
    """``[episodes, A]`` undiscounted return of each agent in each finished episode."""
    success: torch.Tensor | None
    """``[episodes]`` bool, or None when the scenario defines no success."""
    extras: dict[str, torch.Tensor]
    """``{name: [episodes]}`` sums of the scenario's episode metrics (e.g. positional reward)."""


@torch.no_grad()
def collect(
    env: TeamEnv, model: torch.nn.Module, steps: int, generator: torch.Generator | None, deterministic: bool = False
) -> tuple[Rollout, EpisodeStats]:
    """Run ``steps`` steps in every env; returns (Rollout, EpisodeStats)."""
    E, A = env.num_envs, env.n_agents
    obs = env.reset()
    buf: dict[str, list[torch.Tensor]] = {
        k: [] for k in ("obs", "actions", "log_probs", "means", "log_stds", "values", "rewards", "terminated")
    }
    ep_return = torch.zeros(E, A, device=env.device)
    ep_success = torch.zeros(E, dtype=torch.bool, device=env.device)
    ep_length = torch.zeros(E, dtype=torch.long, device=env.device)
    ep_extras: dict[str, torch.Tensor] = {}
    finished_returns, finished_success, finished_extras = [], [], []
    for t in range(steps):
        mean, log_std, value = model(obs)
        if not torch.isfinite(mean).all():  # VMAS would fail on a NaN action with a bare assert
            raise NonFiniteError("training produced a non-finite policy output")
        action = mean if deterministic else D.sample(mean, log_std, generator)
        next_obs, reward, terminated, success, extras = env.step(action)
        for key, x in zip(buf, (obs, action, D.log_prob(action, mean, log_std), mean, log_std, value, reward, terminated)):
            buf[key].append(x)
        ep_return += reward
        ep_length += 1
        for k, v in extras.items():
            ep_extras[k] = ep_extras.get(k, 0.0) + v
        if success is not None:
            ep_success |= success
        last = t == steps - 1
        if terminated.any() or last:
            # Episodes that ended: a termination, or the time limit. An episode restarted after a
            # termination and cut by the end of the rollout is not counted (it is incomplete).
            done = terminated | (ep_length >= steps)
            finished_returns.append(ep_return[done].clone())
            finished_success.append(ep_success[done].clone())
            finished_extras.append({k: v[done].clone() for k, v in ep_extras.items()})
            for v in ep_extras.values():
                v[done] = 0.0
            ep_return[done], ep_success[done], ep_length[done] = 0.0, False, 0
            if not last:
                for i in terminated.nonzero().flatten().tolist():
                    next_obs[i] = env.reset_at(i)[i]  # only env i restarts; the others keep theirs
        obs = next_obs
    # The rollout ends at the time limit: bootstrap from the final observation's value.
    _, _, final_value = model(obs)
    stacked = {k: torch.stack(v) for k, v in buf.items()}
    episode_end = stacked["terminated"].clone()
    episode_end[-1] = True  # the time limit ends every episode still running
    next_values = torch.cat([stacked["values"][1:], final_value.unsqueeze(0)])
    r = Rollout(**stacked, next_values=next_values, episode_end=episode_end)
    stats = EpisodeStats(
        returns=torch.cat(finished_returns),
        success=torch.cat(finished_success) if env.has_success else None,
        extras={k: torch.cat([f[k] for f in finished_extras]) for k in ep_extras},
    )
    return r, stats
