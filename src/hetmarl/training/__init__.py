"""Training: the run (``run.train``), one iteration (``trainer.Trainer``) and where its batch
comes from (``collector.Collector``; ``segments`` for ``ppo.rollout_steps``)."""

from hetmarl.training.collector import Collection, Collector, EpisodeCollector
from hetmarl.training.run import STOP_WINDOW, RunResult, TrainingInterrupted, train
from hetmarl.training.trainer import Trainer, build_collector, iteration_seed

__all__ = [
    "STOP_WINDOW",
    "Collection",
    "Collector",
    "EpisodeCollector",
    "RunResult",
    "Trainer",
    "TrainingInterrupted",
    "build_collector",
    "iteration_seed",
    "train",
]
