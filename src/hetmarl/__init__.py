"""hetmarl: heterogeneous multi-robot reinforcement learning (GPPO / HetGPPO on VMAS).

The Python API, in the order a user meets it::

    cfg = hetmarl.make_config("het_mass", model="hetgppo")   # a checked Config
    result = hetmarl.train(cfg, out="runs/het_mass")          # RunResult
    policy = hetmarl.load_policy(result.run_dir)              # Policy
    actions = policy.act(obs)                                 # TeamEnv or VMAS observations
    summary = hetmarl.evaluate_policy(policy, episodes=100)   # EpisodeSummary

The names are imported when first used, so that ``import hetmarl.deploy.robot_process`` (which
runs without torch) does not import the trainer.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from hetmarl.api import Policy, evaluate_policy, load_policy, make_config
    from hetmarl.config import Config
    from hetmarl.envs import TeamEnv
    from hetmarl.ppo import EpisodeSummary
    from hetmarl.training import RunResult, train

_HOMES = {
    "Config": "hetmarl.config",
    "EpisodeSummary": "hetmarl.ppo",
    "Policy": "hetmarl.api",
    "RunResult": "hetmarl.training",
    "TeamEnv": "hetmarl.envs",
    "evaluate_policy": "hetmarl.api",
    "load_policy": "hetmarl.api",
    "make_config": "hetmarl.api",
    "train": "hetmarl.training",
}

__all__ = ["Config", "EpisodeSummary", "Policy", "RunResult", "TeamEnv", "evaluate_policy", "load_policy", "make_config", "train"]


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'hetmarl' has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
