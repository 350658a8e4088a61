"""A ``Config`` from text: YAML files, ``key=value`` overrides and dotted keys such as
``ppo.lr`` or ``env.kwargs.v_range``, each value checked against the type its field declares.

``hetmarl.presets.resolve_config`` stacks these layers; ``hetmarl.rundir`` reads a run's
config.yaml back with ``config_from_dict``. Every bad key, value or file is one ``HetmarlError``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

from hetmarl.config import Config
from hetmarl.errors import HetmarlError

REMOVED_KEYS = {"train.collect_workers": 1, "train.collect_ahead": False}
"""Keys hetmarl no longer has, and the value that meant "off": a run directory written with
them (config.yaml holds every key) still reads, at that value; any other value is an error."""


def config_from_dict(data: dict) -> Config:
    """Rebuild a Config from ``Config.to_dict()`` output, its values checked (registry names are
    checked by ``hetmarl.presets.check_config``, which ``rundir`` applies to a run's config.yaml)."""
    if not isinstance(data, dict):
        raise HetmarlError(f"a config must be a mapping of sections, got {type(data).__name__}")
    cfg = Config()
    for key, value in flatten(data).items():
        set_key(cfg, key, value)
    return cfg.validate()


def load_yaml(path: str | Path, what: str = "config file") -> dict:
    """A YAML mapping from ``path``; a missing, unreadable or malformed file is one HetmarlError line."""
    path = Path(path)
    if not path.is_file():
        raise HetmarlError(f"{what} {str(path)!r} does not exist")
    try:
        data = yaml.safe_load(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise HetmarlError(f"{what} {str(path)!r} is not a text file (not valid UTF-8)") from None
    except yaml.YAMLError as err:
        raise HetmarlError(f"{what} {str(path)!r} is not valid YAML: {err}".splitlines()[0]) from None
    except OSError as err:
        raise HetmarlError(f"{what} {str(path)!r} cannot be read: {err.strerror}") from None
    if data is None:  # an empty file is a damaged one far more often than a deliberate no-op
        raise HetmarlError(f"{what} {str(path)!r} is empty (or only comments); it must hold a mapping of keys")
    if not isinstance(data, dict):
        raise HetmarlError(f"{what} {str(path)!r} must hold a mapping, got {type(data).__name__}")
    return data


def parse_overrides(overrides: list[str] | dict[str, Any]) -> dict[str, Any]:
    """``["ppo.lr=1e-4", "env.kwargs.v_range=0.4"]`` -> ``{"ppo.lr": 1e-4, ...}`` (YAML-typed values)."""
    if isinstance(overrides, dict):
        return dict(overrides)
    parsed = {}
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise HetmarlError(f"--set expects key=value, got {item!r}")
        try:
            parsed[key.strip()] = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise HetmarlError(f"--set {item!r}: the value is not valid YAML") from None
    return parsed


def set_key(cfg: Config, dotted: str, value: Any) -> None:
    """Set ``section.field`` (or ``env.kwargs.NAME``) on cfg, checking that the key exists."""
    if dotted in REMOVED_KEYS:
        off = REMOVED_KEYS[dotted]
        if type(value) is not type(off) or value != off:
            raise HetmarlError(f"{dotted}={value!r}: hetmarl no longer has {dotted} (CHANGELOG.md); remove it, or set {off!r}")
        return
    parts = dotted.split(".")
    if parts[:2] == ["env", "kwargs"] and len(parts) > 2:
        cfg.env.kwargs = {**cfg.env.kwargs, ".".join(parts[2:]): value}
        return
    if len(parts) == 1 and parts[0] == "preset":
        cfg.preset = value
        return
    sections = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name != "preset"}
    if len(parts) != 2 or parts[0] not in sections:
        valid = ", ".join(f"{s}.*" for s in sections)
        raise HetmarlError(f"unknown config key {dotted!r}; keys look like {valid}")
    section = sections[parts[0]]
    names = [f.name for f in dataclasses.fields(section)]
    if parts[1] not in names:
        raise HetmarlError(f"unknown config key {dotted!r}; {parts[0]} has: {', '.join(names)}")
    setattr(section, parts[1], _coerce(dotted, value, section, parts[1]))


def _coerce(dotted: str, value: Any, section: Any, name: str) -> Any:
    """Light type checking: ints where ints are expected, numbers where floats are."""
    kind = {f.name: f.type for f in dataclasses.fields(section)}[name]
    if value is None:
        if "None" in str(kind):
            return None
        raise HetmarlError(f"{dotted} may not be null")
    if "bool" in str(kind):
        if not isinstance(value, bool):
            raise HetmarlError(f"{dotted} must be true or false, got {value!r}")
        return value
    if "float" in str(kind):
        if isinstance(value, str):  # YAML 1.1 reads "3e-4" as a string
            try:
                value = float(value)
            except ValueError:
                raise HetmarlError(f"{dotted} must be a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise HetmarlError(f"{dotted} must be a number, got {value!r}")
        return float(value)
    if "int" in str(kind) and "float" not in str(kind):
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise HetmarlError(f"{dotted} must be an integer, got {value!r}")
        return value
    if "str" in str(kind) and not isinstance(value, str):
        raise HetmarlError(f"{dotted} must be a string, got {value!r}")
    if "dict" in str(kind) and not isinstance(value, dict):
        raise HetmarlError(f"{dotted} must be a mapping, got {value!r}")
    return value


def flatten(data: dict, prefix: str = "") -> dict[str, Any]:
    """Nested sections to dotted keys (``{"ppo": {"lr": 1}}`` -> ``{"ppo.lr": 1}``); each entry of
    ``env.kwargs`` becomes ``env.kwargs.NAME``, its value kept whole (a scenario's kwarg may be a mapping)."""
    flat: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and dotted != "env.kwargs" and not dotted.startswith("env.kwargs."):
            flat.update(flatten(value, dotted + "."))
        elif dotted == "env.kwargs" and isinstance(value, dict):
            for k, v in value.items():
                flat[f"env.kwargs.{k}"] = v
        else:
            flat[dotted] = value
    return flat
