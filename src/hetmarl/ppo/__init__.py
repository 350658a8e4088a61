"""Multi-agent PPO: rollout collection, per-agent GAE, the clipped update with adaptive KL."""

from hetmarl.errors import NonFiniteError
from hetmarl.ppo.gae import gae
from hetmarl.ppo.rollout import Carry, EpisodeStats, EpisodeSummary, Rollout, collect, collect_rollout
from hetmarl.ppo.update import Batch, make_batch, update

__all__ = [
    "Batch",
    "Carry",
    "EpisodeStats",
    "EpisodeSummary",
    "NonFiniteError",
    "Rollout",
    "collect",
    "collect_rollout",
    "gae",
    "make_batch",
    "update",
]
