"""Multi-agent PPO: rollout collection, per-agent GAE, the clipped update with adaptive KL."""

from hetmarl.errors import NonFiniteError
from hetmarl.ppo.gae import gae
from hetmarl.ppo.rollout import EpisodeStats, Rollout, collect
from hetmarl.ppo.update import Batch, make_batch, update

__all__ = ["Batch", "EpisodeStats", "NonFiniteError", "Rollout", "collect", "gae", "make_batch", "update"]
