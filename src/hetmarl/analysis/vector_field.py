"""The team policy of a 2-agent run as a vector field over both agents' velocities (paper Fig. 3).

The field is ``f(v1, v2) = [f1, f2]``: the x-component of each agent's mean action as executed
(normalised units, [-1, 1]: the tanh of a tanh_normal policy's mean; the env multiplies by
``u_range``) when agent 1 observes x-velocity ``v1`` and
agent 2 observes ``v2``. Every other observation feature is held at 0: both agents at the same
position (so the relative-position edge features are 0; the models never see absolute
positions, so *which* common position does not matter) and y-velocity 0 (het_mass zeroes the
y force, so it stays 0 in every rollout). Only the velocity edge ``v_i - v_j`` is non-zero.

Red rollouts start from the scenario's reset (het_mass: v = [0, 0]) and follow the mean action,
once without and once with deployment noise U(-s, s) on every observation component (the same
noise ``TeamEnv`` applies; added here so the trace can show the true velocities and, separately,
what the noisy policy saw).

A shared-parameter, permutation-equivariant model (GPPO) must satisfy
``f1(a, b) = f2(b, a)``: its field is mirror-symmetric about ``v1 = v2``. ``asymmetry`` measures
the departure from that.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hetmarl.analysis.runs import common_scenario
from hetmarl.config import Config
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, load_run, policy_for
from hetmarl.ppo import distributions as D

EPS = 1e-8  # keeps an all-zero field (symmetric) at asymmetry 0 instead of 0/0


def asymmetry(team_field, eps: float = EPS) -> float:
    """How far a field ``[G, G, 2]`` on a square grid (``field[i, j]`` at ``v1 = axis[i], v2 = axis[j]``)
    is from mirror symmetry about ``v1 = v2``.

    asymmetry = mean_ij |f(v1, v2) - swap(f(v2, v1))| / (mean_ij |f(v1, v2)| + eps),  |.| Euclidean,

    with ``swap([a, b]) = [b, a]``. 0: symmetric (every homogeneous team); at most 2 (the mirror is
    a permutation of the field's own vectors, so the numerator is at most twice the denominator).
    Example: f = [1, 0] everywhere gives sqrt(2).
    """
    f = np.asarray(team_field, dtype=np.float64)
    if f.ndim != 3 or f.shape[0] != f.shape[1] or f.shape[2] != 2:
        raise HetmarlError(f"a team field must have shape [G, G, 2] on a square grid, got {list(f.shape)}")
    mirrored = f.transpose(1, 0, 2)[..., ::-1]  # mirrored[i, j] = swap(f[j, i])
    diff = np.linalg.norm(f - mirrored, axis=-1).mean()
    scale = np.linalg.norm(f, axis=-1).mean()
    return float(diff / (scale + eps))


@dataclass
class Trace:
    """One deterministic episode, as x-velocities in observation units."""

    noise: float
    velocities: np.ndarray
    """``[T + 1, 2]`` true (v1, v2) from the reset on."""
    observed: np.ndarray
    """``[T, 2]`` the (v1, v2) the policy saw at each step it acted (= velocities[:-1] without noise)."""
    reward: float
    """Episode return, averaged over the agents."""


@dataclass
class VectorField:
    run: str
    model: str
    scenario: str
    axis: np.ndarray
    """``[G]`` velocities of the grid, the same for v1 and v2 (symmetric about 0)."""
    field: np.ndarray
    """``[G, G, 2]``: ``field[i, j] = [f1, f2]`` at ``v1 = axis[i]``, ``v2 = axis[j]``."""
    asymmetry: float
    traces: list[Trace] = dataclasses.field(default_factory=list)
    """Rollouts: without noise, then with the requested deployment noise."""

    def summary(self) -> dict:
        return {
            "run": self.run,
            "model": self.model,
            "scenario": self.scenario,
            "asymmetry": self.asymmetry,
            "grid": len(self.axis),
            "vmax": float(self.axis[-1]),
            "rollouts": [{"noise": t.noise, "reward": t.reward, "steps": len(t.velocities) - 1} for t in self.traces],
        }


@dataclass
class _Run:
    run_dir: Path
    cfg: Config
    env: TeamEnv
    model: torch.nn.Module
    traces: list[Trace] = dataclasses.field(default_factory=list)


def team_field(model: torch.nn.Module, env: TeamEnv, axis: torch.Tensor) -> np.ndarray:
    """The mean-action field ``[G, G, 2]`` on ``axis x axis`` (see the module docstring for what is fixed)."""
    v1, v2 = torch.meshgrid(axis, axis, indexing="ij")
    obs = torch.zeros(len(axis), len(axis), 2, env.obs_dim, device=env.device)
    vx = env.vel_slice.start
    obs[..., 0, vx], obs[..., 1, vx] = v1, v2
    with torch.no_grad():
        mean, _, _ = model(obs)
    return D.executed(model, mean)[..., 0].cpu().numpy()


def rollout(run: _Run, noise: float, seed: int) -> Trace:
    """One deterministic episode from a seeded reset, the policy seeing obs + U(-noise, noise)."""
    env, vx = run.env, run.env.vel_slice.start
    env.seed(seed)  # the same initial state (and masses) for every noise level
    obs = env.reset()
    gen = torch.Generator(device=env.device).manual_seed(seed + 1)
    true, seen, total = [], [], 0.0
    with torch.no_grad():
        for _ in range(run.cfg.env.episode_steps):
            observed = obs + (2 * torch.rand(obs.shape, generator=gen, device=env.device) - 1) * noise if noise > 0 else obs
            true.append(obs[0, :, vx].tolist())
            seen.append(observed[0, :, vx].tolist())
            mean, _, _ = run.model(observed)
            obs, reward, terminated, _, _ = env.step(D.executed(run.model, mean))
            total += float(reward.mean())
            if bool(terminated[0]):
                break
    true.append(obs[0, :, vx].tolist())  # where the episode ended (never acted on, so not in ``seen``)
    return Trace(noise, np.array(true), np.array(seen), total)


def _load(run_dirs, checkpoint: str) -> list[_Run]:
    loaded = [(Path(d), *load_run(d, checkpoint)) for d in run_dirs]
    common_scenario(run_dirs, [cfg for _, cfg, _, _ in loaded])
    runs = []
    for run_dir, cfg, state, _ in loaded:
        n = state["signature"]["n_agents"]
        if n != 2:
            raise HetmarlError(f"{str(run_dir)!r} has {n} agents; a vector field over (v1, v2) needs a 2-agent run (e.g. het_mass)")
        # Noise is added by ``rollout`` itself, so the env's own is off.
        env = TeamEnv(dataclasses.replace(cfg.env, obs_noise=0.0), num_envs=1, seed=EVAL_SEED)
        runs.append(_Run(run_dir, cfg, env, policy_for(cfg, state, env)))
    return runs


def vector_fields(
    run_dirs,
    noise: float = 0.3,
    grid: int = 21,
    vmax: float | None = None,
    checkpoint: str = "last",
    seed: int = EVAL_SEED,
) -> list[VectorField]:
    """Fields of several runs of one scenario on one common grid (so panels and asymmetries compare).

    ``vmax`` None: 1.1 x the largest |velocity| any rollout reached or observed (1.0 if none moved).
    """
    if not (isinstance(grid, int) and grid >= 2):
        raise HetmarlError(f"--grid {grid} is out of range; it must be an integer >= 2")
    if not (noise >= 0 and math.isfinite(noise)):
        raise HetmarlError(f"--noise {noise} is out of range; it must be a number >= 0")
    if vmax is not None and not (vmax > 0 and math.isfinite(vmax)):
        raise HetmarlError(f"--vmax {vmax} is out of range; it must be a number > 0")
    runs = _load(list(run_dirs), checkpoint)
    for run in runs:
        run.traces = [rollout(run, 0.0, seed), rollout(run, noise, seed)]
    if vmax is None:
        reached = max(float(np.abs(a).max()) for r in runs for t in r.traces for a in (t.velocities, t.observed))
        vmax = 1.1 * reached if reached > 1e-6 else 1.0
    axis = torch.linspace(-vmax, vmax, grid)
    results = []
    for run in runs:
        f = team_field(run.model, run.env, axis)
        results.append(VectorField(str(run.run_dir), run.cfg.model.name, run.cfg.env.scenario, axis.numpy(), f, asymmetry(f), run.traces))
    return results


def vector_field(run_dir, **kwargs) -> VectorField:
    """The field of one run (see ``vector_fields`` for the arguments)."""
    return vector_fields([run_dir], **kwargs)[0]
