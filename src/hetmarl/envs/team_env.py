"""TeamEnv: a batch of VMAS worlds seen as tensors ``[envs, agents, ...]``.

This module and ``scenarios.py`` (hetmarl's own scenarios) are the only ones that import
``vmas``. It owns what sits between the simulator and a learner: checked scenario kwargs, the
observation layout, observation noise (added here, once, so that it reaches the GNN's edge
features exactly as sensor noise would on a robot), action scaling, and a per-environment
success signal.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from hetmarl.config import EnvConfig
from hetmarl.envs.physics import skip_fixed_entity_friction
from hetmarl.envs.registry import SCENARIOS, spec_for, world_actions
from hetmarl.envs.unpaid_collisions import skip_unpaid_collision_distances
from hetmarl.errors import HetmarlError


@dataclass(frozen=True)
class EnvSignature:
    """What a trained model must agree with to be used on an environment."""

    scenario: str
    n_agents: int
    obs_dim: int
    act_dim: int

    def check(self, other: EnvSignature, what: str) -> None:
        if self != other:
            raise HetmarlError(
                f"{what} was trained on {self.scenario} (agents={self.n_agents}, obs={self.obs_dim}, "
                f"act={self.act_dim}) but the environment is {other.scenario} (agents={other.n_agents}, "
                f"obs={other.obs_dim}, act={other.act_dim})"
            )


@functools.cache
def available_scenarios() -> dict[str, Path]:
    """Every scenario file VMAS ships, by name."""
    # ``vmas.scenarios`` the attribute is a list of names; the module is what holds the files.
    root = Path(importlib.import_module("vmas.scenarios").__file__ or ".").parent
    found: dict[str, Path] = {}
    for dirpath, _, files in os.walk(root):
        for f in files:
            if f.endswith(".py") and not f.startswith("__"):
                found.setdefault(f[:-3], Path(dirpath) / f)
    return dict(sorted(found.items()))


def scenario_class(name: str) -> type | None:
    """The hetmarl scenario class the registry names for ``name`` (None: VMAS's own scenario)."""
    factory = spec_for(name).factory
    if factory is None:
        return None
    module, _, attr = factory.partition(":")
    return getattr(importlib.import_module(module), attr)


@functools.cache
def scenario_kwarg_names(name: str) -> tuple[str, ...]:
    """Keyword arguments a scenario reads (VMAS itself only warns on unknown ones).

    For a hetmarl scenario class: those its own source reads plus those of the VMAS scenario it
    subclasses (every class up its inheritance chain).
    """
    cls = scenario_class(name)
    if cls is None:
        sources = [available_scenarios()[name].read_text()]
    else:
        from vmas.simulator.scenario import BaseScenario  # its docstring's example kwargs are no one's

        chain = cls.__mro__[: cls.__mro__.index(BaseScenario)]
        sources = [inspect.getsource(c) for c in chain]
    names = set()
    for source in sources:
        names.update(re.findall(r"kwargs\.(?:pop|get)\(\s*[\"'](\w+)[\"']", source))
    return tuple(sorted(names))


def check_scenario(name: str, kwargs: dict) -> None:
    scenarios = available_scenarios()
    if name not in scenarios and scenario_class(name) is None:
        ours = [s.name for s in SCENARIOS.values() if s.factory is not None and s.name not in scenarios]
        raise HetmarlError(f"unknown scenario {name!r}; hetmarl adds: {', '.join(ours)}; VMAS has: {', '.join(scenarios)}")
    valid = scenario_kwarg_names(name)
    for key in kwargs:
        if key not in valid:
            raise HetmarlError(f"scenario {name} takes no kwarg {key!r}; it takes: {', '.join(valid) or 'none'}")


SHARED_REWARD_FLAGS = ("shared_rew", "shared_reward", "share_reward", "share_rew")
"""The names VMAS scenarios give their "every agent gets the same reward" flag (navigation and
sampling ``shared_rew``, passage and discovery ``shared_reward``, dispersion ``share_reward``)."""


@dataclass(frozen=True)
class DeclaredReward:
    """A scenario's own statement about its reward: the flag's name and its value."""

    flag: str
    shared: bool


class TeamEnv:
    """``num_envs`` copies of one scenario, stepped together.

    Observations are ``[E, A, obs_dim]`` (zero-padded if agents differ; with
    ``pos_node_feature`` a copy of the position is appended last), actions ``[E, A,
    act_dim]`` in the policy's normalised units (clamped to [-1, 1], then scaled by each agent's
    ``u_range``), rewards ``[E, A]``.
    """

    def __init__(self, cfg: EnvConfig, num_envs: int, device: str | torch.device = "cpu", seed: int = 0, exact_speedups: bool = True):
        """``exact_speedups``: skip work that cannot change the result (``envs.physics``,
        ``envs.unpaid_collisions``); False runs VMAS's step untouched, for benchmarks and the tests that compare the two."""
        import vmas

        check_scenario(cfg.scenario, cfg.kwargs)
        self.cfg = cfg
        self.spec = spec_for(cfg.scenario)
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.obs_noise = float(cfg.obs_noise or 0.0)
        self.vel_noise = float(cfg.vel_noise)
        cls = scenario_class(cfg.scenario)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # VMAS warns about gym spaces; kwargs are checked above
            self.env = vmas.make_env(
                scenario=cfg.scenario if cls is None else cls(),
                num_envs=num_envs,
                device=self.device,
                continuous_actions=True,
                seed=seed,
                clamp_actions=True,
                terminated_truncated=True,
                **cfg.kwargs,
            )
        if exact_speedups:
            skip_fixed_entity_friction(self.env.world)
            skip_unpaid_collision_distances(cfg.scenario, self.env.scenario)
        self.agents = self.env.agents
        self.n_agents = len(self.agents)
        self.obs_sizes = [int(self.env.observation_space[i].shape[0]) for i in range(self.n_agents)]
        self.act_sizes = [self.env.get_agent_action_size(a) for a in self.agents]
        self.sim_obs_dim, self.act_dim = max(self.obs_sizes), max(self.act_sizes)
        self.world_actions = world_actions(self.spec, self.act_sizes, self.act_dim)  # [A][act]: what reaches the world
        self.pos_node_feature = self.spec.pos_node_feature if cfg.pos_node_feature is None else bool(cfg.pos_node_feature)
        # The position copy goes last, after the (zero-padded) simulator observation.
        self.obs_dim = self.sim_obs_dim + (2 if self.pos_node_feature else 0)
        self.u_range = torch.zeros(self.n_agents, self.act_dim, device=self.device)
        for i, agent in enumerate(self.agents):
            self.u_range[i, : self.act_sizes[i]] = torch.as_tensor(agent.u_range, dtype=torch.float32)
        self.pos_slice = slice(*(cfg.pos_slice or self.spec.pos_slice))
        self.vel_slice = slice(*(cfg.vel_slice or self.spec.vel_slice))
        self._check_layout()
        self.noise_gen = torch.Generator(device=self.device)
        self.scenario_overrides: dict[str, object] = {}
        """Scenario parameters set since construction (``set_scenario_param``), by name."""
        self.seed(seed)

    # ------------------------------------------------------------------ layout
    def _check_layout(self) -> None:
        for key, sl in (("env.pos_slice", self.pos_slice), ("env.vel_slice", self.vel_slice)):
            if sl.stop - sl.start != 2 or sl.stop > min(self.obs_sizes):
                raise HetmarlError(
                    f"{key}=[{sl.start}, {sl.stop}] does not fit {self.cfg.scenario}: it must span 2 "
                    f"features inside the observation of size {min(self.obs_sizes)}"
                )
        if max(self.pos_slice.start, self.vel_slice.start) < min(self.pos_slice.stop, self.vel_slice.stop):
            raise HetmarlError("env.pos_slice and env.vel_slice overlap; they must name different features")

    @property
    def signature(self) -> EnvSignature:
        return EnvSignature(self.cfg.scenario, self.n_agents, self.obs_dim, self.act_dim)

    def positions(self, obs: torch.Tensor) -> torch.Tensor:
        return obs[..., self.pos_slice]

    def velocities(self, obs: torch.Tensor) -> torch.Tensor:
        return obs[..., self.vel_slice]

    def true_positions(self) -> torch.Tensor:
        """``[E, A, 2]`` the simulator's positions, free of observation noise (for measures such
        as the deployment's task completion, which judge where the robots really are)."""
        return torch.stack([agent.state.pos for agent in self.agents], dim=-2)

    # ------------------------------------------------------------------ stepping
    @property
    def dt(self) -> float:
        """The simulator's time step (s): one policy step."""
        return float(self.env.world.dt)

    def seed(self, seed: int) -> None:
        """Seed the simulator (VMAS keeps one RNG for the whole process) and the noise."""
        self.env.seed(seed)
        self.noise_gen.manual_seed(seed + 1)

    def reset(self) -> torch.Tensor:
        return self._observe(self.env.reset())

    def reset_at(self, index: int) -> torch.Tensor:
        """Reset one env and return the whole batch's observation (a Python-level loop in VMAS)."""
        return self.reset_many([index])

    def reset_many(self, indices: list[int]) -> torch.Tensor:
        """Reset these envs one by one in VMAS, then observe the whole batch once."""
        for i in indices:
            self.env.reset_at(i, return_observations=False)
        return self._observe(self.env.get_from_scenario(True, False, False, False)[0])

    def step(self, action: torch.Tensor):
        """Advance all envs; returns (obs, reward [E, A], terminated [E], success [E] or None, extras).

        ``extras`` maps each of the scenario's ``episode_metrics`` to a per-env tensor ``[E]``.
        """
        obs, rewards, terminated, _, infos = self.env.step(self.simulator_actions(action))
        reward = torch.stack(rewards, dim=-1)
        success = self._success(infos)
        if self.spec.success == "passed":
            # joint_passage*'s done() is wrong when batched (true only when every env is done).
            terminated = torch.zeros_like(terminated)
        metrics = (*self.spec.episode_metrics, *self.spec.success_metrics)
        extras = {k: infos[0][k].reshape(self.num_envs).float() for k in metrics}
        return self._observe(obs), reward, terminated.bool(), success, extras

    def _success(self, infos) -> torch.Tensor | None:
        if self.spec.success == "goal_reached":
            return self.env.scenario.goal_reached.bool().clone()
        if self.spec.success == "passed":
            return infos[0]["passed"].reshape(self.num_envs).bool()
        return None

    def simulator_actions(self, action: torch.Tensor) -> list[torch.Tensor]:
        """``[E, A, act_dim]`` policy actions as VMAS takes them: per agent, clamped to [-1, 1] and
        scaled by its ``u_range``, its own action size."""
        scaled = action.clamp(-1.0, 1.0) * self.u_range.to(action.device)
        return [scaled[:, i, : self.act_sizes[i]] for i in range(self.n_agents)]

    def team_observation(self, obs_list: list[torch.Tensor]) -> torch.Tensor:
        """VMAS's per-agent observations ``[E, obs_i]`` as the team's ``[E, A, obs_dim]``, without
        noise: zero-padded, with the position copy where ``pos_node_feature`` asks for it."""
        obs = torch.zeros(obs_list[0].shape[0], self.n_agents, self.obs_dim, device=obs_list[0].device)
        for i, o in enumerate(obs_list):
            obs[:, i, : self.obs_sizes[i]] = o
        if self.pos_node_feature:  # a clean copy: the noise below then perturbs it independently
            obs[..., self.sim_obs_dim :] = obs[..., self.pos_slice]
        return obs

    def _observe(self, obs_list) -> torch.Tensor:
        obs = self.team_observation(obs_list)
        if self.obs_noise > 0:
            noise = torch.rand(obs.shape, generator=self.noise_gen, device=self.device)
            obs = obs + (2 * noise - 1) * self.obs_noise
        if self.vel_noise > 0:
            vel = obs[..., self.vel_slice]
            noise = torch.rand(vel.shape, generator=self.noise_gen, device=self.device)
            obs[..., self.vel_slice] = vel + (2 * noise - 1) * self.vel_noise
        return obs

    @property
    def has_success(self) -> bool:
        return self.spec.success is not None

    def shares_reward(self) -> DeclaredReward | None:
        """The scenario's own statement whether every agent gets the same reward: the first of
        ``SHARED_REWARD_FLAGS`` it holds as a boolean; None when it makes none."""
        for flag in SHARED_REWARD_FLAGS:
            value = getattr(self.env.scenario, flag, None)
            if isinstance(value, bool):
                return DeclaredReward(flag, value)
        return None

    # ------------------------------------------------------------------ curricula, rendering
    def set_scenario_param(self, name: str, value) -> None:
        if not hasattr(self.env.scenario, name):
            raise HetmarlError(f"scenario {self.cfg.scenario} has no parameter {name!r}")
        setattr(self.env.scenario, name, value)
        self.scenario_overrides[name] = value  # what a collection worker's copy of the scenario must be told

    def scenario_param(self, name: str):
        return getattr(self.env.scenario, name)

    def render(self, index: int = 0):
        """One RGB frame of env ``index`` (headless)."""
        return self.env.render(mode="rgb_array", env_index=index, visualize_when_rgb=False)
