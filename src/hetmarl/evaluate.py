"""Evaluation of a trained run: rollouts of its checkpoint, optionally under deployment noise.

Reads only what a run wrote (config.yaml and a checkpoint); never trains.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from pathlib import Path

import torch

from hetmarl.config import Config, EnvConfig
from hetmarl.envs import EnvSignature, TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.models import build_model
from hetmarl.ppo import EpisodeStats, collect
from hetmarl.rundir import RunDir
from hetmarl.threads import torch_threads

EVAL_SEED = 12345  # evaluation episodes differ from every training iteration's


def load_run(run_dir: str | Path, checkpoint: str = "last") -> tuple[Config, dict, Path]:
    """A run's config, the state of one of its checkpoints, and that checkpoint's file."""
    run = RunDir(run_dir)
    state, path = run.load_checkpoint(checkpoint)
    return run.config, state, path


def policy_for(cfg: Config, state: dict, env: TeamEnv) -> torch.nn.Module:
    """The checkpoint's model, after checking it fits ``env``."""
    EnvSignature(**state["signature"]).check(env.signature, "the checkpoint")
    model = build_model(cfg.model, env).to(env.device)
    model.load_state_dict(state["model"])
    return model.eval()


def seeded_rounds(
    env_cfg: EnvConfig, model_for: Callable[[TeamEnv], torch.nn.Module], episodes: int, seed: int = EVAL_SEED, device: str = "cpu"
) -> Iterator[tuple[TeamEnv, torch.nn.Module, int]]:
    """(env, model, round seed) for each of the resets that ``episodes`` seeded episodes are spread
    over (see ``play``), the env seeded with the round seed right before it is handed out."""
    from hetmarl.envs import spec_for

    rounds = max(1, min(spec_for(env_cfg.scenario).eval_rounds, episodes))
    sizes = [episodes // rounds + (r < episodes % rounds) for r in range(rounds)]
    env: TeamEnv | None = None
    for r, size in enumerate(sizes):
        if env is None or env.num_envs != size:
            env = TeamEnv(env_cfg, num_envs=size, device=device, seed=seed)
            model = model_for(env)
        env.seed(seed + r)  # VMAS keeps one RNG for the process: seed right before the reset
        yield env, model, seed + r


def play(
    env_cfg: EnvConfig,
    model_for: Callable[[TeamEnv], torch.nn.Module],
    episodes: int,
    seed: int = EVAL_SEED,
    deterministic: bool = True,
    device: str = "cpu",
) -> EpisodeStats:
    """Play ``episodes`` seeded episodes; returns ``EpisodeStats`` of all of them.

    ``model_for(env)`` builds the policy for the env. Episodes are spread over the scenario's
    ``eval_rounds`` resets (seeds ``seed``, ``seed + 1``, ...) because some scenarios draw their
    randomness once per reset for the whole batch.
    """
    parts: list[EpisodeStats] = []
    for env, model, round_seed in seeded_rounds(env_cfg, model_for, episodes, seed, device):
        generator = torch.Generator(device=env.device).manual_seed(round_seed)
        parts.append(collect(env, model, env_cfg.episode_steps, generator, deterministic=deterministic)[1])
    return EpisodeStats.concat(parts)


def evaluate(
    run_dir: str | Path,
    episodes: int = 100,
    obs_noise: float = 0.0,
    deterministic: bool = True,
    checkpoint: str = "last",
    seed: int = EVAL_SEED,
    device: str = "cpu",
) -> dict:
    """Mean and std of the per-agent episode return and the success rate over ``episodes``."""
    if episodes < 1:
        raise HetmarlError(f"--episodes {episodes} is out of range; it must be >= 1")
    if not (obs_noise >= 0 and math.isfinite(obs_noise)):
        raise HetmarlError(f"--obs-noise {obs_noise} is out of range; it must be a number >= 0")
    cfg, state, path = load_run(run_dir, checkpoint)
    env_cfg = dataclasses.replace(cfg.env, obs_noise=obs_noise)
    with torch_threads(cfg.train.threads):  # the run's collection setting, not left behind for the caller
        stats = play(env_cfg, lambda env: policy_for(cfg, state, env), episodes, seed, deterministic, device)
    summary = stats.summary()
    return {
        "run": str(run_dir),
        "checkpoint": path.name,
        "iteration": int(state["iteration"]),
        "scenario": cfg.env.scenario,
        "model": cfg.model.name,
        "episodes": summary.episodes,
        "obs_noise": obs_noise,
        "deterministic": deterministic,
        "reward_mean": summary.reward_mean,
        "reward_std": summary.reward_std,
        "success": summary.success,
    }
