"""Collect one batch from a TeamEnv with the current policy.

By default every iteration starts from a freshly seeded reset and runs ``env_cfg.max_steps``
steps in all environments, so a batch holds exactly one episode per environment (plus restarts
after a termination). Starting each iteration from a seed makes a resumed run replay the
uninterrupted one exactly, without having to save the simulator's state.

With ``ppo.rollout_steps`` (``collect_segment``) an episode spans several shorter rollouts: a
rollout hands its episodes in progress to the next one (``Carry``), and each cut bootstraps from
the value of the observation where the next rollout goes on. The trainer still starts from a
seeded reset, once per *segment* of ``max_steps / rollout_steps`` rollouts, and checkpoints for
resuming only there, so resume stays exact. From that reset, ``staggered_start`` runs the
policy until the envs' episodes are spread over the segment's phases, so that each rollout, not
only the segment, holds early and late steps of episodes, as a whole-episode batch does.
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

    @staticmethod
    def concat(parts: list[EpisodeStats]) -> EpisodeStats:
        """The episodes of several rollouts (the iterations of one segment) as one set."""
        success = None if parts[0].success is None else torch.cat([p.success for p in parts if p.success is not None])
        return EpisodeStats(
            returns=torch.cat([p.returns for p in parts]),
            success=success,
            extras={k: torch.cat([p.extras[k] for p in parts]) for k in parts[0].extras},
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
    ep_whole: torch.Tensor | None = None
    """``[E]`` bool: the episode began at a reset with ``ep_length`` 0, so reaching the time limit
    completes it (False after a restart inside ``staggered_start``, which keeps the env's place)."""


def collect(
    env: TeamEnv, model: torch.nn.Module, steps: int, generator: torch.Generator | None, deterministic: bool = False
) -> tuple[Rollout, EpisodeStats]:
    """Run ``steps`` steps in every env from a reset; returns (Rollout, EpisodeStats)."""
    rollout, stats, _ = collect_segment(env, model, steps, generator, deterministic)
    return rollout, stats


@torch.no_grad()
def collect_segment(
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
    of ``steps``, a segment starts from a reset or from ``staggered_start``, and a termination
    restarts its env in place (checked here)."""
    E, A = env.num_envs, env.n_agents
    time_limit = time_limit or steps
    buf: dict[str, list[torch.Tensor]] = {
        k: [] for k in ("obs", "actions", "log_probs", "means", "log_stds", "values", "rewards", "terminated")
    }
    if carry is None:
        obs = env.reset()
        ep_return = torch.zeros(E, A, device=env.device)
        ep_success = torch.zeros(E, dtype=torch.bool, device=env.device)
        ep_length = torch.zeros(E, dtype=torch.long, device=env.device)
        ep_extras: dict[str, torch.Tensor] = {}
        ep_whole = torch.ones(E, dtype=torch.bool, device=env.device)
    else:
        obs, ep_return, ep_success, ep_length, ep_extras = carry.obs, carry.ep_return, carry.ep_success, carry.ep_length, carry.ep_extras
        ep_whole = carry.ep_whole if carry.ep_whole is not None else torch.ones(E, dtype=torch.bool, device=env.device)
    # Checked once here, not every step: no episode in progress may reach its time limit before
    # the rollout's last step (there the cut bootstraps it; inside, the next value would not).
    if int(ep_length.max()) + steps > time_limit:
        raise RuntimeError(f"a time limit of {time_limit} steps falls inside a rollout of {steps}; segments must start from a reset")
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
        if last:
            # The rollout ends at the time limit, or is cut where the next one goes on: either way
            # the return is bootstrapped from the value of where each episode stands, before any
            # restart below.
            _, _, final_value = model(next_obs)
        if terminated.any() or last:
            # Episodes that ended: a termination, or the time limit. An episode cut by the end of
            # the rollout, or restarted in place (below), is not counted there (incomplete).
            limit = ep_length >= time_limit
            done = terminated | limit
            counted = terminated | (limit & ep_whole)
            finished_returns.append(ep_return[counted].clone())
            finished_success.append(ep_success[counted].clone())
            finished_extras.append({k: v[counted].clone() for k, v in ep_extras.items()})
            for v in ep_extras.values():
                v[done] = 0.0
            # A termination restarts the env in place: its time limit stays where it was, on a
            # rollout's last step, and the restarted episode counts only if it terminates too.
            ep_return[done], ep_success[done] = 0.0, False
            ep_whole[terminated & ~limit] = False
            ep_length[limit], ep_whole[limit] = 0, True
            if not last or continues:
                for i in done.nonzero().flatten().tolist():
                    next_obs[i] = env.reset_at(i)[i]  # only env i restarts; the others keep theirs
        obs = next_obs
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
    return r, stats, (Carry(obs, ep_return, ep_success, ep_length, ep_extras, ep_whole) if continues else None)


@torch.no_grad()
def staggered_start(env: TeamEnv, model: torch.nn.Module, steps: int, rollouts: int, generator: torch.Generator | None) -> Carry:
    """The start of a segment whose episodes last ``rollouts`` rollouts of ``steps`` steps, the
    episodes spread over them: env e's episode is ``(e % rollouts) * steps`` steps old, so that
    every rollout holds every phase of an episode (from the same reset, all envs would be at the
    same step of their episodes in each rollout, and each update would see one phase only).

    The ages are reached by running the policy from a reset, each env starting its episode (a
    restart in place) its age before the end; these warm-up steps are simulated, not trained on.
    A termination during them restarts the env without moving its time limit, and the restarted
    episode is counted only if it terminates (``Carry.ep_whole``)."""
    E, A = env.num_envs, env.n_agents
    age = (torch.arange(E, device=env.device) % rollouts) * steps
    warmup = int(age.max())
    starts_at = warmup - age  # the warm-up step where each env begins its episode
    obs = env.reset()
    ep_return = torch.zeros(E, A, device=env.device)
    ep_success = torch.zeros(E, dtype=torch.bool, device=env.device)
    ep_length = torch.zeros(E, dtype=torch.long, device=env.device)
    ep_whole = torch.ones(E, dtype=torch.bool, device=env.device)
    ep_extras: dict[str, torch.Tensor] = {}
    for t in range(warmup + 1):
        starting = (starts_at == t).nonzero().flatten().tolist() if t > 0 else []
        if starting:  # (at t = 0 the reset above began them)
            obs[starting] = env.reset_many(starting)[starting]
            ep_return[starting], ep_success[starting], ep_length[starting], ep_whole[starting] = 0.0, False, 0, True
            for v in ep_extras.values():
                v[starting] = 0.0
        if t == warmup:
            break
        mean, log_std, _ = model(obs)
        obs, reward, terminated, success, extras = env.step(D.sample(mean, log_std, generator))
        ep_return += reward
        ep_length += 1
        for k, v in extras.items():
            ep_extras[k] = ep_extras.get(k, 0.0) + v
        if success is not None:
            ep_success |= success
        if terminated.any():
            ended = terminated.nonzero().flatten().tolist()
            obs[ended] = env.reset_many(ended)[ended]
            ep_return[ended], ep_success[ended], ep_whole[ended] = 0.0, False, False
            for v in ep_extras.values():
                v[ended] = 0.0
    return Carry(obs, ep_return, ep_success, ep_length, ep_extras, ep_whole)
