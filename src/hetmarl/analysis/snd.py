"""System Neural Diversity (SND) of a trained run: how different its agents' policies are when
they see the same inputs (behavioural heterogeneity, paper §2; the authors' follow-up measure).

    d(i, j) = mean over observations o and slots k of W2(pi_i(o)_k, pi_j(o)_k)
    SND     = mean of d(i, j) over the pairs i < j

W2 is the Wasserstein-2 distance between the diagonal-Gaussian action distributions (means and
std's both count). ``pi_i(o)`` is the team of copies of agent i: every slot runs agent i's
networks on the stored team observation o, sending and receiving messages with them too. The
observations come from the run's own team acting with its mean actions on seeded evaluation
episodes, so every pair is compared on states the team really visits.

SND is 0 exactly for every shared-parameter model (gppo, ippo, mappo, and gppo-index, whose agents
differ only by the index they are fed: that is behavioural typing, ``typing_diagnosis``), and
positive for hetgppo from initialisation on (each agent's layers are initialised separately).

``on`` chooses what is compared (``SND_BASES``): ``policy``, the policy's Gaussians over every
action dimension (the definition above, the default); ``world``, over the dimensions that reach
the world (``envs.world_actions``: het_mass discards y); ``executed``, those dimensions clamped to
[-1, 1] as the environment executes them. Each result says which one it is.

The arithmetic lives in ``hetmarl.models.diversity`` (training logs it, and training sits below
the analyses); this module re-exports it as the one public API.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import torch

from hetmarl.config import Config
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, load_run, policy_for, seeded_rounds
from hetmarl.models.diversity import SND_BASES, check_basis, copies_policy, pairwise_distances, snd, snd_of, w2_diag_gaussian
from hetmarl.ppo import collect
from hetmarl.threads import torch_threads

__all__ = [
    "SND_BASES",
    "SNDResult",
    "copies_policy",
    "measure_snd",
    "pairwise_distances",
    "snd",
    "team_observations",
    "w2_diag_gaussian",
]


def rollout_observations(
    cfg: Config, state: dict, episodes: int, seed: int = EVAL_SEED, obs_noise: float = 0.0
) -> tuple[torch.nn.Module, torch.Tensor]:
    """The checkpoint's model and ``[N, A, obs_dim]`` observations of its team's seeded episodes
    (mean actions, the episodes of ``hetmarl eval``; N = episodes x episode steps)."""
    if episodes < 1:
        raise HetmarlError(f"--episodes {episodes} is out of range; it must be >= 1")
    # The run's own training noise is replaced: the measure is taken on the observations asked for.
    env_cfg = dataclasses.replace(cfg.env, obs_noise=obs_noise)
    parts, model = [], None
    with torch_threads(cfg.train.threads):
        for env, model, _ in seeded_rounds(env_cfg, lambda env: policy_for(cfg, state, env), episodes, seed):
            rollout, _ = collect(env, model, env_cfg.episode_steps, None, deterministic=True)
            parts.append(rollout.obs.flatten(0, 1))
    assert model is not None, "episodes >= 1 gives at least one round"
    return model, torch.cat(parts)


def team_observations(cfg: Config, state: dict, episodes: int, seed: int = EVAL_SEED, obs_noise: float = 0.0) -> torch.Tensor:
    """``[N, A, obs_dim]`` observations from rollouts of the run's team (mean actions)."""
    return rollout_observations(cfg, state, episodes, seed, obs_noise)[1]


BASIS_WORDS = {
    "policy": "the policy's Gaussians over every action dimension",
    "world": "the policy's Gaussians over the action dimensions that reach the world",
    "executed": "the executed actions (clamped to [-1, 1]) over the dimensions that reach the world",
}


@dataclass
class SNDResult:
    run: str
    model: str
    scenario: str
    value: float
    """SND: the mean of ``matrix`` over the pairs i < j."""
    matrix: list[list[float]]
    """``[A][A]`` d(i, j), symmetric with a zero diagonal."""
    observations: int
    """Team observations the distances are averaged over."""
    on: str = "policy"
    """What was compared: one of ``SND_BASES`` (``BASIS_WORDS`` says it in words)."""
    dimensions: list[list[int]] = dataclasses.field(default_factory=list)
    """``[A][...]``: the action dimensions counted, per agent's slot."""

    @property
    def basis(self) -> str:
        return BASIS_WORDS[self.on]

    def summary(self) -> dict:
        return dataclasses.asdict(self)


def world_mask(cfg: Config, act_dim: int) -> torch.Tensor:
    """``[A, act_dim]`` bool: the action dimensions of each slot that reach the world."""
    from hetmarl.envs import TeamEnv

    env = TeamEnv(cfg.env, num_envs=1)
    return torch.tensor(env.world_actions)[:, :act_dim]


def measure_snd(run_dir: str | Path, episodes: int = 20, checkpoint: str = "last", seed: int = EVAL_SEED, on: str = "policy") -> SNDResult:
    """SND of a run's checkpoint on the observations of ``episodes`` seeded noise-free episodes,
    on the basis ``on`` (one of ``SND_BASES``)."""
    check_basis(on)
    cfg, state, _ = load_run(run_dir, checkpoint)
    if on == "executed" and cfg.model.distribution != "squashed_mean":
        raise HetmarlError(
            f"--on executed measures clamped Gaussians, and {str(run_dir)!r} trained a {cfg.model.distribution} "
            "policy (squashed by tanh, never clamped); use --on policy or --on world"
        )
    model, obs = rollout_observations(cfg, state, episodes, seed)
    with torch_threads(cfg.train.threads):
        act_dim = int(model(obs[:1])[0].shape[-1])
        world = world_mask(cfg, act_dim) if on != "policy" else torch.ones(obs.shape[-2], act_dim, dtype=torch.bool)
        d = pairwise_distances(model, obs, on, world)
    dims = [[k for k in range(act_dim) if world[i, k]] for i in range(len(world))]
    return SNDResult(str(run_dir), cfg.model.name, cfg.env.scenario, snd_of(d), d.tolist(), len(obs), on, dims)
