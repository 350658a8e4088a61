"""Diagnose behavioural typing (paper §6): is a team's heterogeneity in its networks, or only in
what its shared network is fed?

Three measures on one run, all on seeded noise-free evaluation episodes played with mean actions:

- **apparent heterogeneity**: the mean over steps and pairs i < j of W2 between agent i's action
  distribution on *its own* observation and agent j's on its own: how differently the team acts.
  Beside it, **SND** on the same observations: how differently its networks act on the *same*
  input (``hetmarl.analysis.snd``). A shared policy with apparent > 0 and SND = 0 is typing:
  its agents act differently only because their inputs differ (an index, a velocity, a place).
- **swap test**: at ``step`` (default mid-episode) two agents exchange roles (``RoleSwap``) and
  the per-agent return from then on, and the success, are compared with the unswapped episodes
  of the same seeds. A typed shared policy re-types after the swap and keeps the team's reward;
  truly heterogeneous networks, now driving the other robot's body, usually lose it.
- **role flips under noise** (teams of up to ``MAX_FLIP_AGENTS``): along an episode played under
  observation noise U(-s, s), at each step the team's noisy action distributions are matched to
  the noise-free ones of the same state (the permutation of agents with the least total W2); the
  step is a flip when that matching is not the identity, i.e. the noise made the agents swap
  roles. The fraction of flipped steps is reported for each noise level; 0 at noise 0.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from hetmarl.analysis.snd import pairwise_distances, w2_diag_gaussian
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, load_run, policy_for, seeded_rounds
from hetmarl.models.diversity import snd_of
from hetmarl.ppo import distributions as D
from hetmarl.threads import torch_threads

MAX_FLIP_AGENTS = 4
"""Role flips try every permutation of the agents: 24 for 4 agents; beyond that they are skipped."""


def apparent_heterogeneity(model: nn.Module, obs: torch.Tensor) -> float:
    """Mean over observations and pairs i < j of W2(pi_i(o_i), pi_j(o_j)): the team as it acts."""
    with torch.no_grad():
        mean, log_std, _ = model(obs.reshape(-1, *obs.shape[-2:]))
    std = log_std.exp()
    n = mean.shape[-2]
    if n < 2:
        return 0.0
    i, j = torch.triu_indices(n, n, offset=1)
    return float(w2_diag_gaussian(mean[:, i], std[:, i], mean[:, j], std[:, j]).mean())


class RoleSwap(nn.Module):
    """The team with agents' roles permuted while ``active``: slot k acts for robot ``perm[k]``.

    The wrapped model sees the observations with their slots permuted (slot k gets robot
    ``perm[k]``'s), and its outputs are permuted back, so each physical robot gets the action of
    the slot that now plays it: with per-agent networks, robot ``perm[k]`` is driven by agent k's
    networks. For ``gppo-index`` this is exactly feeding the robots each other's index (slot k
    carries index k), and for a shared model without an index it changes nothing at all (the
    team is permutation-equivariant): a shared team re-types by construction.
    """

    perm: torch.Tensor  # buffers, declared for the type checker
    inverse: torch.Tensor

    def __init__(self, model: nn.Module, perm: list[int]):
        super().__init__()
        self.model, self.active = model, False
        self.register_buffer("perm", torch.tensor(perm), persistent=False)
        self.register_buffer("inverse", torch.argsort(self.perm), persistent=False)

    def forward(self, obs: torch.Tensor):
        if not self.active:
            return self.model(obs)
        mean, log_std, value = self.model(obs.index_select(-2, self.perm.to(obs.device)))
        back = self.inverse.to(obs.device)
        return mean.index_select(-2, back), log_std.index_select(-2, back), value.index_select(-1, back)


def swap_permutation(n_agents: int, agents: tuple[int, int]) -> list[int]:
    a, b = agents
    if a == b or not (0 <= a < n_agents and 0 <= b < n_agents):
        raise HetmarlError(f"cannot swap agents {a} and {b} in a team of {n_agents}: name two different agents")
    perm = list(range(n_agents))
    perm[a], perm[b] = b, a
    return perm


@dataclass
class Episodes:
    """What ``play_episodes`` recorded, ``[T, E, ...]``; a terminated env stops counting."""

    obs: torch.Tensor
    rewards: torch.Tensor
    """``[T, E, A]``, 0 once an env has terminated."""
    alive: torch.Tensor
    """``[T, E]`` bool: the env was still in its episode when it acted at step t."""
    success: torch.Tensor | None
    """``[E]`` bool: the scenario's success at some step of the episode (None: it defines none)."""


@torch.no_grad()
def play_episodes(env, steps: int, act: Callable[[torch.Tensor, int], torch.Tensor]) -> Episodes:
    """One episode per env from a reset, ``act(obs, t)`` giving the actions; no restarts."""
    obs = env.reset()
    alive = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
    success = torch.zeros_like(alive)
    seen, rewards, alives = [], [], []
    for t in range(steps):
        action = act(obs, t)
        seen.append(obs)
        alives.append(alive)
        obs, reward, terminated, reached, _ = env.step(action)
        rewards.append(reward * alive.unsqueeze(-1))
        if reached is not None:
            success = success | (reached & alive)
        alive = alive & ~terminated
    return Episodes(torch.stack(seen), torch.stack(rewards), torch.stack(alives), success if env.has_success else None)


def role_flips(model: nn.Module, obs: torch.Tensor, noisy_obs: torch.Tensor) -> torch.Tensor:
    """``[...]`` bool: the team's actions on ``noisy_obs`` match its noise-free actions on ``obs``
    best under a permutation of the agents other than the identity (ties go to the identity)."""
    return flipped(model(noisy_obs), model(obs))


def flipped(noisy: tuple[torch.Tensor, ...], clean: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """``role_flips`` from the model's outputs (mean, log_std, ...) on the noisy and clean observations."""
    mean, std = noisy[0], noisy[1].exp()
    clean_mean, clean_std = clean[0], clean[1].exp()
    # cost[..., k, m]: W2 between agent k's noisy action and agent m's noise-free one.
    cost = w2_diag_gaussian(mean.unsqueeze(-2), std.unsqueeze(-2), clean_mean.unsqueeze(-3), clean_std.unsqueeze(-3))
    n = cost.shape[-1]
    slots = torch.arange(n, device=cost.device)
    perms = list(itertools.permutations(range(n)))  # the identity first: argmin keeps it on ties
    totals = torch.stack([cost[..., slots, list(p)].sum(-1) for p in perms], dim=-1)
    return totals.argmin(dim=-1) != 0


@dataclass
class TypingDiagnosis:
    run: str
    model: str
    scenario: str
    observations: int
    snd: float
    apparent: float
    swap_step: int
    swap_agents: tuple[int, int]
    returns: list[float]
    """Per-agent return from ``swap_step`` on, unswapped (mean over episodes)."""
    swapped_returns: list[float]
    """The same with the two agents' roles exchanged at ``swap_step``."""
    success: float | None
    swapped_success: float | None
    levels: list[float]
    flips: list[float] | None
    """Fraction of steps with a role flip at each noise level (None: team too large)."""
    noisy_returns: list[float]
    """Per-agent episode return (mean over agents and episodes) at each noise level."""

    def summary(self) -> dict:
        return dataclasses.asdict(self)

    def reading(self) -> str:
        if self.snd > 0:
            return "the networks differ (SND > 0): behavioural heterogeneity in the parameters"
        if self.apparent > 0:
            return "shared networks acting differently (SND 0, apparent > 0): behavioural typing"
        return "shared networks acting alike (SND 0, apparent 0): homogeneous behaviour"

    def markdown(self) -> str:
        a, b = self.swap_agents
        lines = [
            f"{self.model} on {self.scenario} ({self.run}), {self.observations} team observations",
            "",
            "| measure | unswapped | swapped |",
            "|---|---|---|",
            f"| SND (networks on the same input) | {self.snd:.4f} | |",
            f"| apparent heterogeneity (the team as it acts) | {self.apparent:.4f} | |",
        ]
        for k, (r, s) in enumerate(zip(self.returns, self.swapped_returns)):
            lines.append(f"| agent {k} return from step {self.swap_step} (swap {a}<->{b}) | {r:.3f} | {s:.3f} |")
        if self.success is not None and self.swapped_success is not None:
            lines.append(f"| success | {self.success:.2f} | {self.swapped_success:.2f} |")
        lines += ["", "| noise | role flips | return |", "|---|---|---|"]
        for i, level in enumerate(self.levels):
            flips = f"{self.flips[i]:.3f}" if self.flips is not None else "-"
            lines.append(f"| {level:g} | {flips} | {self.noisy_returns[i]:.3f} |")
        return "\n".join([*lines, "", f"reading: {self.reading()}"])


def diagnose_typing(
    run_dir: str | Path,
    episodes: int = 20,
    levels: list[float] | tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0),
    checkpoint: str = "last",
    swap_step: int | None = None,
    swap_agents: tuple[int, int] = (0, 1),
    seed: int = EVAL_SEED,
) -> TypingDiagnosis:
    """The three measures of the module docstring on ``episodes`` seeded episodes of one run."""
    if episodes < 1:
        raise HetmarlError(f"--episodes {episodes} is out of range; it must be >= 1")
    if not levels or any(not (s >= 0 and math.isfinite(s)) for s in levels):
        raise HetmarlError(f"noise levels {list(levels)} must be finite numbers >= 0 (at least one)")
    cfg, state, _ = load_run(run_dir, checkpoint)
    steps = cfg.env.episode_steps
    step = steps // 2 if swap_step is None else swap_step
    if not 0 <= step < steps:
        raise HetmarlError(f"--swap-step {step} is out of range; it must be in [0, {steps}) for {steps}-step episodes")
    n = state["signature"]["n_agents"]
    perm = swap_permutation(n, swap_agents)
    env_cfg = dataclasses.replace(cfg.env, obs_noise=0.0)  # the noise levels are added here, on top of clean observations
    plain: list[Episodes] = []
    swapped: list[Episodes] = []
    noisy: list[list[Noisy]] = []  # [round][level]
    with torch_threads(cfg.train.threads):
        for env, model, round_seed in seeded_rounds(env_cfg, lambda env: policy_for(cfg, state, env), episodes, seed):
            plain.append(_episodes_with_swap(env, RoleSwap(model, perm), steps, swap_step=None))
            env.seed(round_seed)  # the same episodes again, roles swapped from ``step`` on
            swapped.append(_episodes_with_swap(env, RoleSwap(model, perm), steps, step))
            noisy.append([_noisy_episodes(env, model, steps, s, round_seed) for s in levels])
        obs = torch.cat([e.obs[e.alive] for e in plain])  # [N, A, obs_dim]: every step the team acted
        d = pairwise_distances(model, obs)
        apparent = apparent_heterogeneity(model, obs)
    by_level = [[r[i] for r in noisy] for i in range(len(levels))]
    flips = [sum(p.flipped for p in ps) / max(1, sum(p.counted for p in ps)) for ps in by_level] if n <= MAX_FLIP_AGENTS else None
    return TypingDiagnosis(
        str(run_dir), cfg.model.name, cfg.env.scenario, len(obs), snd_of(d), apparent, step, (swap_agents[0], swap_agents[1]),
        _returns_from(plain, step), _returns_from(swapped, step), _success_rate(plain), _success_rate(swapped),
        [float(s) for s in levels], flips, [float(torch.cat([p.returns for p in ps]).mean()) for ps in by_level],
    )  # fmt: skip


def _returns_from(parts: list[Episodes], step: int) -> list[float]:
    """Per-agent return from ``step`` to the episode's end, mean over the episodes."""
    return torch.cat([p.rewards[step:].sum(0) for p in parts]).mean(0).tolist()


def _success_rate(parts: list[Episodes]) -> float | None:
    flags = [p.success for p in parts if p.success is not None]
    return float(torch.cat(flags).float().mean()) if flags else None


def _episodes_with_swap(env, swap: RoleSwap, steps: int, swap_step: int | None) -> Episodes:
    """The round's episodes with mean actions, the roles swapped from ``swap_step`` on (None: never)."""

    def act(obs: torch.Tensor, t: int) -> torch.Tensor:
        swap.active = swap_step is not None and t >= swap_step
        return D.executed(swap.model, swap(obs)[0])

    return play_episodes(env, steps, act)


@dataclass
class Noisy:
    flipped: int
    counted: int
    """Steps with a role flip, of the steps counted (0 of 0 when the team is too large to match)."""
    returns: torch.Tensor
    """``[E]`` per-agent episode return."""


def _noisy_episodes(env, model: nn.Module, steps: int, noise: float, round_seed: int) -> Noisy:
    """The round's episodes played under U(-noise, noise) observation noise (the same draws,
    scaled, at every level), matching each step's actions to the noise-free ones."""
    env.seed(round_seed)
    generator = torch.Generator(device=env.device).manual_seed(round_seed + 1)
    flips: list[torch.Tensor] = []

    def act(obs: torch.Tensor, t: int) -> torch.Tensor:
        seen = obs + (2 * torch.rand(obs.shape, generator=generator, device=env.device) - 1) * noise if noise > 0 else obs
        acted = model(seen)
        if env.n_agents <= MAX_FLIP_AGENTS:
            flips.append(flipped(acted, model(obs)))
        return D.executed(model, acted[0])

    played = play_episodes(env, steps, act)
    counted = torch.stack(flips)[played.alive] if flips else torch.zeros(0, dtype=torch.bool)
    return Noisy(int(counted.sum()), int(counted.numel()), played.rewards.sum(0).mean(-1))
