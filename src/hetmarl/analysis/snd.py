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
from hetmarl.models.diversity import copies_policy, pairwise_distances, snd, snd_of, w2_diag_gaussian
from hetmarl.ppo import collect
from hetmarl.threads import torch_threads

__all__ = [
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

    def summary(self) -> dict:
        return dataclasses.asdict(self)


def measure_snd(run_dir: str | Path, episodes: int = 20, checkpoint: str = "last", seed: int = EVAL_SEED) -> SNDResult:
    """SND of a run's checkpoint on the observations of ``episodes`` seeded noise-free episodes."""
    cfg, state, _ = load_run(run_dir, checkpoint)
    model, obs = rollout_observations(cfg, state, episodes, seed)
    with torch_threads(cfg.train.threads):
        d = pairwise_distances(model, obs)
    return SNDResult(str(run_dir), cfg.model.name, cfg.env.scenario, snd_of(d), d.tolist(), len(obs))
