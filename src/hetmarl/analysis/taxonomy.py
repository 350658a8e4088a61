"""Where a team sits in the paper's taxonomy (§2), with the evidence for each axis.

- **P, physical**: the simulator's agents, as ``envs.physical_attributes`` reports them (mass,
  shape and size, action range and multiplier, force and speed limits, drag and friction,
  dynamics, sensors, observation and action sizes, ...). Any attribute that differs between
  agents makes the team physically heterogeneous. They are read after several seeded resets,
  because some scenarios draw physical properties on every reset (het_mass its masses).
- **B, behavioural**: the SND of the trained policies (``analysis.snd``). SND is measured on the
  policy's outputs, in the normalised action units that ``TeamEnv`` scales by each agent's
  ``u_range``: every action dimension ranges over [-1, 1], a range of 2. The team is
  behaviourally heterogeneous when SND exceeds ``snd_fraction`` of that range (default 1 %:
  0.02), so that float noise or a freshly initialised head's tiny spread is not read as
  behaviour, while any policy difference an agent could act on counts. Parameter sharing gives
  SND 0 exactly. Without a trained run, B is unknown.
- **B_s / B_d, objective**: the agents' reward signals compared step by step over rollouts (of
  the trained policy, sampled; or, for a scenario alone, of uniformly random actions). Equal on
  every step, within ``reward_tolerance``, is one shared objective (B_s); else different
  objectives (B_d). This tests the signals, which is stricter than the paper's "same reward
  function": a local reward of the same form (each agent paying for its own collisions) shows as
  B_d when the agents' collisions differ. A scenario that declares the answer (its
  ``shared_rew``, ``shared_reward`` or ``share_reward`` flag, ``envs.SHARED_REWARD_FLAGS``) is
  taken at its word: a declared flag wins over the sample, which is reported beside it, because
  a sample can miss the steps where individual rewards differ (random actions rarely reach
  the event that pays one agent alone). A sampled verdict says how sure it is: B_d needs one
  step of proof, and is given with the share of episodes that showed a difference; B_s is given
  with the share of episodes that, were it so often, would have shown one with 95 % probability
  (``1 - 0.05 ** (1 / episodes)``).

Whether a homogeneous model *appears* heterogeneous (behavioural typing, §5) is another
question, for ``hetmarl typing``; here shared parameters are simply not B.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from hetmarl.analysis.references import RandomTeam
from hetmarl.analysis.snd import measure_snd
from hetmarl.config import Config, EnvConfig
from hetmarl.envs import TeamEnv, check_scenario
from hetmarl.envs.physical_attributes import physical_attributes
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, policy_for, seeded_rounds
from hetmarl.models import MODELS
from hetmarl.ppo import collect
from hetmarl.presets import resolve_config
from hetmarl.rundir import RunDir
from hetmarl.threads import torch_threads

SND_FRACTION = 0.01
"""B when SND > this fraction of the action range (see the module docstring)."""
ACTION_RANGE = 2.0
"""Range of one action dimension in the units SND is measured in: the policy's [-1, 1]."""
MISS_PROBABILITY = 0.05
"""A sampled B_s holds up to a share of differing episodes this unlikely to show none."""
REWARD_TOLERANCE = 1e-5
"""Two rewards are equal when they differ by at most this, absolutely or relative to their size."""
PHYSICAL_RESETS = 3
"""Seeded resets the physical attributes are read after (draws per reset show as changes)."""


@dataclass
class Taxonomy:
    subject: str
    """The run directory or scenario name that was asked about."""
    kind: str
    """``run`` or ``scenario``."""
    scenario: str
    model: str | None
    classes: list[str]
    """The team's class, or every class still possible when B is unknown."""
    physical: dict
    behavioural: dict
    objective: dict

    def summary(self) -> dict:
        return asdict(self)

    def report(self) -> str:
        """A short human-readable report: the class, then the evidence per axis."""
        what = f"{self.model} run {self.subject}" if self.kind == "run" else f"scenario {self.scenario} (no trained run)"
        verdict = self.classes[0] if len(self.classes) == 1 else f"one of {', '.join(self.classes)} (B unknown)"
        return "\n".join(
            [f"{what}: {verdict}", *_physical_lines(self.physical), *_behaviour_lines(self.behavioural), *_objective_lines(self.objective)]
        )


def taxonomy(
    subject: str | Path,
    episodes: int = 20,
    snd_fraction: float = SND_FRACTION,
    reward_tolerance: float = REWARD_TOLERANCE,
    checkpoint: str = "last",
    seed: int = EVAL_SEED,
) -> Taxonomy:
    """Classify a run directory (config.yaml inside) or a scenario name (hetmarl's or any VMAS one)."""
    if episodes < 1:
        raise HetmarlError(f"--episodes {episodes} is out of range; it must be >= 1")
    for name, value in (("--snd-fraction", snd_fraction), ("--reward-tolerance", reward_tolerance)):
        if not (value >= 0 and math.isfinite(value)):
            raise HetmarlError(f"{name} {value} is out of range; it must be a number >= 0")
    run, cfg = _open(str(subject))
    # Rewards and behaviour are judged on the task itself, free of observation noise.
    env_cfg = dataclasses.replace(cfg.env, obs_noise=0.0, vel_noise=0.0)
    with torch_threads(cfg.train.threads):
        physical = _physical(TeamEnv(env_cfg, num_envs=1, seed=seed), seed)
        if run is None:
            generator = torch.Generator().manual_seed(seed)
            # RandomTeam returns its random action as the "mean": played with deterministic=True.
            team = _Team("uniformly random actions", lambda env: RandomTeam(env.act_dim, generator), deterministic=True)
            behavioural: dict = {"heterogeneous": None, "note": "unknown (no trained run)"}
        else:
            state, path = run.load_checkpoint(checkpoint)
            # Sampled actions: the rewards are compared over more of the state space than the mean visits.
            team = _Team(f"the trained policy ({path.name}, actions sampled)", lambda env: policy_for(cfg, state, env), deterministic=False)
            behavioural = _behavioural(run, cfg, episodes, snd_fraction, checkpoint, seed)
        objective = _objective(env_cfg, team, episodes, reward_tolerance, seed)
    classes = classify(physical["heterogeneous"], behavioural["heterogeneous"], objective["shared"])
    kind, model = ("scenario", None) if run is None else ("run", cfg.model.name)
    return Taxonomy(str(subject), kind, cfg.env.scenario, model, classes, physical, behavioural, objective)


@dataclass(frozen=True)
class _Team:
    """Who plays the reward rollouts."""

    description: str
    model_for: Callable[[TeamEnv], torch.nn.Module]
    deterministic: bool


def _open(subject: str) -> tuple[RunDir | None, Config]:
    """A run when ``subject`` names a directory or a path; else a scenario as ``hetmarl train`` sets it up."""
    path = Path(subject)
    if path.is_dir() or len(path.parts) > 1:
        run = RunDir(path)  # no config.yaml: "not a run directory", one line
        return run, run.config
    try:
        check_scenario(subject, {})
    except HetmarlError as err:
        raise HetmarlError(f"{err} (and {subject!r} is no run directory)") from None
    return None, resolve_config(subject, "fast")


# ---------------------------------------------------------------------------- the three axes
def _physical(env: TeamEnv, seed: int) -> dict:
    draws = []
    for r in range(PHYSICAL_RESETS):
        env.seed(seed + r)  # VMAS keeps one RNG for the process: seed right before the reset
        env.reset()
        draws.append(physical_attributes(env))
    first = draws[0]
    keys = [k for k in first[0] if k != "name"]
    differs = [k for k in keys if any(_differ([a.get(k) for a in agents]) for agents in draws)]
    per_reset = [k for k in keys if any(_differ([agents[i].get(k) for agents in draws]) for i in range(env.n_agents))]
    return {
        "heterogeneous": bool(differs),
        "agents": [a["name"] for a in first],
        "differs": {k: [a.get(k) for a in first] for k in differs},
        "drawn_per_reset": {k: [[agents[i].get(k) for agents in draws] for i in range(env.n_agents)] for k in per_reset},
        "resets": PHYSICAL_RESETS,
        "compared": keys,
        "attributes": first,
    }


def _differ(values: list) -> bool:
    return any(v != values[0] for v in values[1:])


def _behavioural(run: RunDir, cfg: Config, episodes: int, fraction: float, checkpoint: str, seed: int) -> dict:
    threshold = fraction * ACTION_RANGE
    shared = MODELS[cfg.model.name].shared
    result = measure_snd(run.path, episodes=episodes, checkpoint=checkpoint, seed=seed)
    above = result.value > threshold
    note = f"SND {result.value:.4g} {'>' if above else '<='} {threshold:.4g} ({fraction:g} of the action range {ACTION_RANGE:g})"
    if shared:
        note += "; shared parameters (apparent heterogeneity through typing: `hetmarl typing`)"
    return {
        "heterogeneous": above,
        "snd": result.value,
        "matrix": result.matrix,
        "observations": result.observations,
        "threshold": threshold,
        "fraction": fraction,
        "action_range": ACTION_RANGE,
        "shared_parameters": shared,
        "note": note,
    }


def _objective(env_cfg: EnvConfig, team: _Team, episodes: int, tolerance: float, seed: int) -> dict:
    unequal, gaps, totals, declared = [], [], [], None
    # The evaluation's episodes (spread over the scenario's seeded resets), as SND's observations.
    for env, model, round_seed in seeded_rounds(env_cfg, team.model_for, episodes, seed):
        generator = torch.Generator(device=env.device).manual_seed(round_seed)
        rewards = collect(env, model, env_cfg.episode_steps, generator, deterministic=team.deterministic)[0].rewards  # [T, E, A]
        gap = (rewards - rewards[..., :1]).abs()
        unequal.append((gap > tolerance * rewards[..., :1].abs().clamp(min=1.0)).any(-1))  # [T, E]
        gaps.append(gap.max())
        totals.append(rewards.sum((0, 1)))
        declared = env.shares_reward()
    steps = torch.cat([u.flatten() for u in unequal])
    differing = sum(int(u.any(0).sum()) for u in unequal)  # episodes with at least one unequal step
    sampled_shared = not bool(steps.any())
    shared = sampled_shared if declared is None else declared.shared
    agreeing = episodes - differing if shared else differing
    return {
        "shared": shared,
        "basis": "sampled" if declared is None else "declared",
        "declared_shared": None if declared is None else declared.shared,
        "declared_flag": None if declared is None else declared.flag,
        "sampled_shared": sampled_shared,
        "policy": team.description,
        "episodes": episodes,
        "episodes_differing": differing,
        "agreement": agreeing / episodes,
        "undetected_share": 1 - MISS_PROBABILITY ** (1 / episodes) if sampled_shared else None,
        "steps": int(steps.numel()),
        "unequal_steps": int(steps.sum()),
        "max_difference": float(torch.stack(gaps).max()),
        "tolerance": tolerance,
        "mean_reward": [float(x) for x in torch.stack(totals).sum(0) / steps.numel()],
    }


def classify(physical: bool, behavioural: bool | None, shared: bool) -> list[str]:
    """The paper's class for each value B may take (one when B is known)."""
    options = [False, True] if behavioural is None else [behavioural]
    names = []
    for b in options:
        if not b:
            names.append("P\\B" if physical else "homogeneous")
        else:
            names.append(("P∩" if physical else "") + ("B_s" if shared else "B_d") + ("" if physical else "\\P"))
    return names


# ---------------------------------------------------------------------------- the report
def _value(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _physical_lines(p: dict) -> list[str]:
    compared = f"{len(p['compared'])} attributes compared after {p['resets']} resets"
    if not p["heterogeneous"]:
        return [f"  P  physical:    identical agents ({compared})"]
    lines = [f"  P  physical:    heterogeneous ({compared}); differing:"]
    for key, values in p["differs"].items():
        per_agent = ", ".join(f"{name} {_value(v)}" for name, v in zip(p["agents"], values))
        drawn = p["drawn_per_reset"].get(key)
        if drawn is not None:
            ranges = ", ".join(f"{min(d):.4g}..{max(d):.4g}" if all(isinstance(x, float) for x in d) else str(d) for d in drawn)
            per_agent += f" (drawn on every reset; over the resets: {ranges})"
        lines.append(f"       {key}: {per_agent}")
    return lines


def _behaviour_lines(b: dict) -> list[str]:
    if b["heterogeneous"] is None:
        return [f"  B  behavioural: {b['note']}"]
    return [f"  B  behavioural: {'heterogeneous' if b['heterogeneous'] else 'not heterogeneous'}: {b['note']}"]


def _objective_lines(o: dict) -> list[str]:
    name = "shared (B_s)" if o["shared"] else "different (B_d)"
    n = o["episodes"]
    if o["sampled_shared"]:
        sample = f"rewards equal on all {o['steps']} steps of {n} episodes of {o['policy']}"
    else:
        sample = (
            f"rewards differ on {o['unequal_steps']} of {o['steps']} steps (up to {o['max_difference']:.4g}), "
            f"in {o['episodes_differing']} of {n} episodes of {o['policy']}"
        )
    if o["basis"] == "declared":
        agrees = "the sample agrees" if o["sampled_shared"] == o["shared"] else "the sample alone would say otherwise"
        return [f"  objective:      {name}: the scenario declares {o['declared_flag']}={o['declared_shared']}; {agrees}: {sample}"]
    if o["shared"]:
        share, chance = f"{o['undetected_share']:.0%}", f"{1 - MISS_PROBABILITY:.0%}"
        sure = f"a difference in more than {share} of episodes would have shown with {chance} probability"
    else:
        sure = "one unequal step is proof"
    return [f"  objective:      {name}, sampled (the scenario declares no flag): {sample}; {sure}"]
