"""Presets and scenario defaults: from a scenario name, a preset and the user's layers to one
resolved, fully checked ``Config``.

The layers, later ones winning (``hetmarl.config`` explains each field):

    dataclass defaults -> preset (fast | paper) -> the scenario's defaults (``envs.registry``)
    -> YAML file (--config) -> ``key=value`` overrides (--set) -> CLI flags

This floor sits above ``config`` (the dataclasses) and the registries (scenarios in ``envs``,
model families in ``models``, curricula in ``curriculum``), so that each name is checked against
the one list of choices its registry owns.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hetmarl.config import Config, EnvConfig, check_choice
from hetmarl.config_text import config_from_dict, flatten, load_yaml, parse_overrides, set_key
from hetmarl.curriculum import check_curriculum
from hetmarl.envs.registry import scenario_defaults
from hetmarl.models import check_model_config

# Both presets train the model defaults (``config.ModelConfig``: the authors' width 128 and relu).
# The paper preset is appendix A's PPO settings; the fast preset changes PPO and training settings
# only. Its iteration budget is a fallback: each built-in scenario's own budget (its registry
# entry's ``fast``) wins, so that budget lives in one place.
PRESETS: dict[str, dict[str, Any]] = {
    # The paper's appendix A, table 1.
    "paper": {
        "ppo.batch_size": 60_000,
        "ppo.minibatch_size": 4_096,
        "ppo.epochs": 40,
        "ppo.lr": 5e-5,
        "ppo.clip": 0.2,
        "ppo.gamma": 0.99,
        "ppo.gae_lambda": 0.9,
        "ppo.entropy_coeff": 0.0,
        "ppo.kl_coeff": 0.01,
        "ppo.kl_target": 0.01,
        "train.iterations": 500,
    },
    # Tuned for wall-clock on a 2-core laptop: fewer, larger gradient steps per frame.
    "fast": {
        "ppo.batch_size": 30_000,
        "ppo.minibatch_size": 6_000,
        "ppo.epochs": 8,
        "ppo.lr": 1e-3,
        "train.iterations": 60,
    },
}


def check_config(cfg: Config) -> Config:
    """Every check: the values (``Config.validate``) and the names each registry owns."""
    cfg.validate()
    check_model_config(cfg.model)
    check_curriculum(cfg)
    return cfg


def resolve_config(
    scenario: str | None = None,
    preset: str = "fast",
    file: str | Path | None = None,
    overrides: list[str] | dict[str, Any] | None = None,
) -> Config:
    """Build and check a Config from the layers described in the module docstring."""
    check_choice("--preset", preset, tuple(PRESETS))
    layers: list[dict[str, Any]] = [dict(PRESETS[preset]), {"preset": preset}]
    file_layer = flatten(load_yaml(file)) if file is not None else {}
    override_layer = parse_overrides(overrides or [])
    name = scenario or override_layer.get("env.scenario") or file_layer.get("env.scenario")
    if name is None:
        name = EnvConfig.scenario
    layers.append({"env.scenario": name, **scenario_defaults(name, preset)})
    layers += [file_layer, override_layer]
    if scenario is not None:
        layers.append({"env.scenario": scenario})

    cfg = Config()
    for layer in layers:
        for key, value in layer.items():
            set_key(cfg, key, value)
    return check_config(cfg)


def checked_config_from_dict(data: Any) -> Config:
    """A Config rebuilt from ``Config.to_dict()`` output (a run's config.yaml), fully checked."""
    return check_config(config_from_dict(data))
