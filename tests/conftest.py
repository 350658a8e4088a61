import pytest
import torch

from hetmarl.presets import resolve_config

torch.set_num_threads(1)

TINY = [
    "ppo.batch_size=800",
    "ppo.minibatch_size=400",
    "ppo.epochs=2",
    "train.iterations=3",
    "train.checkpoint_every=1",
    # One thread: tests may share the machine, and two threads on a busy 2-core machine crawl.
    "train.update_threads=1",
]


def tiny_config(scenario="het_mass", model="hetgppo", extra=()):
    """A real but very small training config (4 envs x 200 steps on het_mass)."""
    return resolve_config(scenario, "fast", overrides=[f"model.name={model}", *TINY, *extra])


@pytest.fixture
def tiny():
    return tiny_config
