"""Collect a rollout from a TeamEnv with the current policy.

``collect`` runs whole episodes from a reset: ``steps`` steps in every environment, a termination
restarting its environment in place. ``collect_rollout`` is the same loop for rollouts that go on
from the episodes in progress at the end of the last one (``Carry``, for ``ppo.rollout_steps``):
each cut bootstraps from the value of the observation where the next rollout goes on.

``Rollout.terminated`` is the simulator's termination; ``Rollout.at_limit`` marks where an episode
reached its time limit (always a rollout's last step), and ``ppo.time_limit`` decides in
``make_batch`` whether that ends the return too.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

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
    at_limit: torch.Tensor
    """The episode reached its time limit at step t (only ever on the last step)."""

    @property
    def frames(self) -> int:
        return self.rewards.shape[0] * self.rewards.shape[1]


@dataclass(frozen=True)
class EpisodeSummary:
    """What a set of episodes scored, on the per-agent return: an episode's return averaged over
    its agents, the one number training logs and evaluation reports."""

    reward_mean: float
    """Mean per-agent return; NaN over no episodes."""
    reward_std: float
    """Standard deviation of the per-agent return across episodes (torch's, Bessel-corrected); 0
    for fewer than two episodes, where it is undefined."""
    success: float | None
    """Fraction of the episodes that succeeded (NaN over no episodes); None when the scenario
    defines no success."""
    episodes: int


@dataclass
class EpisodeStats:
    returns: torch.Tensor
    """``[episodes, A]`` undiscounted return of each agent in each finished episode."""
    success: torch.Tensor | None
    """``[episodes]`` bool, or None when the scenario defines no success."""
    extras: dict[str, torch.Tensor]
    """``{name: [episodes]}`` sums of the scenario's episode metrics (e.g. positional reward)."""

    @staticmethod
    def concat(parts: list[EpisodeStats]) -> EpisodeStats:
        """The episodes of several rollouts of one scenario (a round's iterations, an evaluation's
        rounds) as one set, in the order of ``parts``."""
        success = None if parts[0].success is None else torch.cat([p.success for p in parts if p.success is not None])
        return EpisodeStats(
            returns=torch.cat([p.returns for p in parts]),
            success=success,
            extras={k: torch.cat([p.extras[k] for p in parts]) for k in parts[0].extras},
        )

    def summary(self) -> EpisodeSummary:
        """Mean and spread of the per-agent return, and the success rate, over these episodes."""
        returns = self.returns.mean(-1)
        return EpisodeSummary(
            reward_mean=float(returns.mean()) if len(returns) else math.nan,
            reward_std=float(returns.std()) if len(returns) > 1 else 0.0,
            success=float(self.success.float().mean()) if self.success is not None else None,
            episodes=len(returns),
        )


@dataclass
class Carry:
    """The episodes in progress at the end of a rollout that the next rollout continues."""

    obs: torch.Tensor
    """``[E, A, obs_dim]`` where each env goes on (a fresh episode's first one after a termination)."""
    ep_return: torch.Tensor
    ep_success: torch.Tensor
    ep_length: torch.Tensor
    """``[E]`` steps towards each episode's time limit."""
    ep_extras: dict[str, torch.Tensor]
    ep_whole: torch.Tensor
    """``[E]`` bool: the episode began at a reset with ``ep_length`` 0, so reaching the time limit
    completes it (False after a restart in place, which keeps the env's place in the schedule)."""

    @staticmethod
    def start(env: TeamEnv, obs: torch.Tensor) -> Carry:
        """Every env at the first step of a whole episode, observing ``obs``."""
        E, device = env.num_envs, env.device
        zeros = torch.zeros(E, dtype=torch.bool, device=device)
        return Carry(obs, torch.zeros(E, env.n_agents, device=device), zeros, torch.zeros(E, dtype=torch.long, device=device), {}, ~zeros)

    def add_step(self, reward: torch.Tensor, success: torch.Tensor | None, extras: dict[str, torch.Tensor]) -> None:
        """Count one step of every env's episode."""
        self.ep_return += reward
        self.ep_length += 1
        for k, v in extras.items():
            self.ep_extras[k] = self.ep_extras.get(k, 0.0) + v
        if success is not None:
            self.ep_success |= success

    def clear(self, envs: torch.Tensor | list[int]) -> None:
        """Zero the return, success and episode metrics of ``envs`` (their episode begins again);
        their time limit and ``ep_whole`` are the caller's to set."""
        self.ep_return[envs], self.ep_success[envs] = 0.0, False
        for v in self.ep_extras.values():
            v[envs] = 0.0

    def restart(self, env: TeamEnv, envs: list[int], whole: bool) -> None:
        """Reset ``envs`` and begin their episodes again: a whole episode with its time limit
        restarted, or (``whole`` False) a restart in place that keeps the env's time limit."""
        self.obs[envs] = env.reset_many(envs)[envs]
        self.clear(envs)
        self.ep_whole[envs] = whole
        if whole:
            self.ep_length[envs] = 0


def collect(
    env: TeamEnv, model: torch.nn.Module, steps: int, generator: torch.Generator | None, deterministic: bool = False
) -> tuple[Rollout, EpisodeStats]:
    """Run ``steps`` steps in every env from a reset; returns (Rollout, EpisodeStats)."""
    rollout, stats, _ = collect_rollout(env, model, steps, generator, deterministic)
    return rollout, stats


VALUE_CHUNK = 8192
"""Team observations per forward pass when a rollout's values are computed after it: large
products, and activations that stay small."""


def batched_value(value: Callable[[torch.Tensor], torch.Tensor], obs: torch.Tensor) -> torch.Tensor:
    """``value`` over ``obs [T, E, A, obs_dim]`` in chunks of ``VALUE_CHUNK`` team observations."""
    flat = obs.flatten(0, 1)
    out = torch.cat([value(chunk) for chunk in flat.split(VALUE_CHUNK)])
    return out.unflatten(0, obs.shape[:2])


@torch.no_grad()
def collect_rollout(
    env: TeamEnv,
    model: torch.nn.Module,
    steps: int,
    generator: torch.Generator | None,
    deterministic: bool = False,
    carry: Carry | None = None,
    time_limit: int | None = None,
    continues: bool = False,
) -> tuple[Rollout, EpisodeStats, Carry | None]:
    """``steps`` steps in every env, from ``carry`` (None: a reset). Episodes end at a termination
    or after ``time_limit`` steps (default ``steps``). ``continues``: the next rollout goes on from
    the returned Carry, so nothing is cut here but the bootstrap; else episodes still running at
    the end are cut (and counted only if they reached the time limit), and the Carry is None.

    An episode's time limit may only fall on a rollout's last step: ``time_limit`` is a multiple
    of ``steps``, the first rollout starts from a reset or from a carry whose episodes stand at
    multiples of ``steps``, and a termination restarts its env in place (checked here)."""
    time_limit = time_limit or steps
    buf: dict[str, list[torch.Tensor]] = {
        k: [] for k in ("obs", "actions", "log_probs", "means", "log_stds", "rewards", "terminated", "values")
    }
    c = carry if carry is not None else Carry.start(env, env.reset())
    obs = c.obs
    # Checked once here, not every step: no episode in progress may reach its time limit before
    # the rollout's last step (there ``at_limit`` marks it; inside, the next value would not be its own).
    if int(c.ep_length.max()) + steps > time_limit:
        raise RuntimeError(f"a time limit of {time_limit} steps falls inside a rollout of {steps}; start episodes on a rollout's step 0")
    finished_returns, finished_success, finished_extras = [], [], []
    at_limit = torch.zeros(steps, *c.ep_whole.shape, dtype=torch.bool, device=c.ep_whole.device)
    act = getattr(model, "act", model)  # ActorCritic.act, or any module returning all three
    for t in range(steps):
        mean, log_std, value = act(obs)
        if not torch.isfinite(mean).all():  # VMAS would fail on a NaN action with a bare assert
            raise NonFiniteError("training produced a non-finite policy output")
        action = mean if deterministic else D.sample(mean, log_std, generator)
        next_obs, reward, terminated, success, extras = env.step(D.executed(model, action))
        for key, x in zip(buf, (obs, action, D.log_prob(action, mean, log_std), mean, log_std, reward, terminated)):
            buf[key].append(x)
        if value is not None:
            buf["values"].append(value)
        c.add_step(reward, success, extras)
        last = t == steps - 1
        if last:
            # Where each episode stands, before any restart below: the bootstrap where the next
            # rollout goes on (and at the time limit with ppo.time_limit=bootstrap).
            final_obs = next_obs.clone()
        if terminated.any() or last:
            # Episodes that ended: a termination, or the time limit. An episode cut by the end of
            # the rollout, or restarted in place (below), is not counted there (incomplete).
            limit = c.ep_length >= time_limit
            if last:
                at_limit[-1] = limit
            done = terminated | limit
            counted = terminated | (limit & c.ep_whole)
            finished_returns.append(c.ep_return[counted].clone())
            finished_success.append(c.ep_success[counted].clone())
            finished_extras.append({k: v[counted].clone() for k, v in c.ep_extras.items()})
            # A termination restarts the env in place: its time limit stays where it was, on a
            # rollout's last step, and the restarted episode counts only if it terminates too.
            c.clear(done)
            c.ep_whole[terminated & ~limit] = False
            c.ep_length[limit], c.ep_whole[limit] = 0, True
            if not last or continues:
                for i in done.nonzero().flatten().tolist():
                    next_obs[i] = env.reset_at(i)[i]  # only env i restarts; the others keep theirs
        obs = next_obs
    stacked = {k: torch.stack(v) for k, v in buf.items() if k != "values"}
    if buf["values"]:
        values = torch.cat([torch.stack(buf["values"]), act(final_obs)[2].unsqueeze(0)])
    else:  # a critic of its own: every observation valued in one batched pass
        values = batched_value(
            cast(Callable[[torch.Tensor], torch.Tensor], model.value), torch.cat([stacked["obs"], final_obs.unsqueeze(0)])
        )
    episode_end = stacked["terminated"].clone()
    episode_end[-1] = True  # the time limit ends every episode still running
    r = Rollout(**stacked, values=values[:-1], next_values=values[1:], episode_end=episode_end, at_limit=at_limit)
    stats = EpisodeStats(
        returns=torch.cat(finished_returns),
        success=torch.cat(finished_success) if env.has_success else None,
        extras={k: torch.cat([f[k] for f in finished_extras]) for k in c.ep_extras},
    )
    c.obs = obs
    return r, stats, (c if continues else None)
