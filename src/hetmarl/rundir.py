"""The one reader of a run directory.

A run directory (written by ``hetmarl.training``) holds::

    config.yaml          the fully resolved config
    metrics.csv          one row per iteration
    checkpoints/         iter_NNNNNN.pt (the last few) and best.pt
    tensorboard/         TensorBoard events

Every command that studies a run reads it through ``RunDir``, so a damaged file is reported the
same way everywhere: one ``HetmarlError`` line naming the file and what is wrong with it.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

from hetmarl.checkpoint import load_checkpoint, resolve_checkpoint
from hetmarl.config import Config
from hetmarl.config_text import load_yaml
from hetmarl.errors import HetmarlError
from hetmarl.logger import read_metrics
from hetmarl.presets import checked_config_from_dict

CONFIG_FILE = "config.yaml"
METRICS_FILE = "metrics.csv"
CONFIG_SECTIONS = ("env", "model", "ppo", "train", "preset")
"""Top-level keys of every config.yaml train has written (``Config.to_dict``)."""
ADDED_LATER = {
    ("model", "distribution"): "squashed_mean",
    ("model", "value_norm"): False,
    ("model", "critic"): "shared",
    ("model", "policy_init_gain"): 0.01,
    ("ppo", "time_limit"): "bootstrap",
}
"""Keys that config.yaml files written before them lack, with the value those runs trained with
(the key's default describes new runs)."""


class RunDir:
    """A run directory: its config (read once), its metrics and its checkpoints by name."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not (self.path / CONFIG_FILE).is_file():
            raise HetmarlError(f"{str(self.path)!r} is not a run directory (no {CONFIG_FILE})")

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    @property
    def name(self) -> str:
        return self.path.name

    @cached_property
    def config(self) -> Config:
        return read_config(self.path / CONFIG_FILE)

    def metrics(self) -> list[dict[str, float]]:
        """Rows of metrics.csv ([] when the run has not finished an iteration yet)."""
        path = self.path / METRICS_FILE
        return read_metrics(path) if path.is_file() else []

    def checkpoint_path(self, which: str = "last") -> Path:
        """``last``, ``best``, an iteration number or a file name under checkpoints/."""
        return resolve_checkpoint(self.path, which)

    def load_checkpoint(self, which: str = "last") -> tuple[dict, Path]:
        """The checked checkpoint state and the file it came from."""
        path = self.checkpoint_path(which)
        return load_checkpoint(path), path


def open_runs(paths) -> list[RunDir]:
    return [RunDir(p) for p in paths]


def read_config(path: str | Path) -> Config:
    """A config.yaml as a fully checked Config; a damaged file is one line naming it."""
    path = Path(path)
    data = load_yaml(path, "run config")  # missing, unreadable, not YAML, empty, not a mapping
    # train writes every section, preset last: a missing one means a cut file, which would
    # otherwise load with defaults in place of the run's own values.
    missing = [key for key in CONFIG_SECTIONS if key not in data]
    if missing:
        raise HetmarlError(f"{str(path)!r} lacks {', '.join(missing)}: a run's config.yaml has every section (a truncated file?)")
    for (section, key), value in ADDED_LATER.items():
        if isinstance(data[section], dict):
            data[section].setdefault(key, value)
    try:
        return checked_config_from_dict(data)
    except HetmarlError as err:
        raise HetmarlError(f"{str(path)!r}: {err}") from None
