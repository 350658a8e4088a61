"""Run state on disk: written atomically, read with ``weights_only=True``, checked on load.

A checkpoint is a plain dict of state dicts and numbers. It is written to a temporary file in
the same directory, flushed to disk and renamed over the target, so a crash leaves either the
old file or the new one, never half of one.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import torch

from hetmarl.errors import HetmarlError, first_line

FORMAT_VERSION = 2
"""2: the collector's state under ``collector``. 1 kept it under ``collection_since_reset`` and
``collection_pending``; ``load_checkpoint`` reads both."""
REQUIRED_KEYS = ("format_version", "iteration", "frames", "model", "optimizer", "kl_coeff", "signature", "config")
_ITER_FILE = re.compile(r"iter_(\d{6,})\.pt$")


def current_umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux: /proc)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    # Elsewhere the only way is to set it and put it back; another thread may see 0 in between.
    old = os.umask(0)
    os.umask(old)
    return old


def atomic_write_bytes(path: Path, write) -> None:
    """Call ``write(file_object)`` on a temp file, fsync it, then rename it to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file 0600; give it the mode a plain open() would, so others can read runs.
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, lambda f: f.write(text.encode()))


def save_checkpoint(path: Path, state: dict) -> None:
    atomic_write_bytes(path, lambda f: torch.save(state, f))


def load_checkpoint(path: str | Path) -> dict:
    """Load and sanity-check a checkpoint; bad files raise HetmarlError, never a traceback."""
    path = Path(path)
    if not path.is_file():
        raise HetmarlError(f"checkpoint {str(path)!r} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a truncated or foreign file
        raise HetmarlError(f"checkpoint {str(path)!r} is corrupt or not a hetmarl checkpoint ({first_line(err)})") from None
    if not isinstance(state, dict) or any(k not in state for k in REQUIRED_KEYS):
        raise HetmarlError(f"checkpoint {str(path)!r} is not a hetmarl checkpoint (missing keys)")
    if state["format_version"] == 1:
        state = _from_format_1(state, path)
    if state["format_version"] != FORMAT_VERSION:
        raise HetmarlError(f"checkpoint {str(path)!r} has format {state['format_version']}, this hetmarl reads 1 and {FORMAT_VERSION}")
    return state


def _from_format_1(state: dict, path: Path) -> dict:
    """A format-1 checkpoint in format 2: the records of a segment's collections move under
    ``collector``, and their weights from ``state`` to ``weights``; the earliest format-1 files
    lack ``elapsed_s`` (0) and ``callbacks`` (none)."""
    if state.get("collection_pending") is not None:
        raise HetmarlError(f"checkpoint {str(path)!r} was collecting ahead (train.collect_ahead), which this hetmarl no longer has")
    records = [{"seed": r["seed"], "weights": r["state"], "overrides": r["overrides"]} for r in state.get("collection_since_reset", [])]
    rest = {k: v for k, v in state.items() if k not in ("collection_since_reset", "collection_pending")}
    collector = {"since_reset": records} if records else {}
    return {"elapsed_s": 0.0, "callbacks": []} | rest | {"format_version": FORMAT_VERSION, "collector": collector}


def _iteration_of(path: Path) -> int:
    match = _ITER_FILE.search(path.name)
    return int(match.group(1)) if match else -1


class CheckpointDir:
    """``RUN/checkpoints/iter_NNNNNN.pt`` (the last ``keep`` of them) and ``best.pt``."""

    def __init__(self, run_dir: Path, keep: int):
        self.root = Path(run_dir) / "checkpoints"
        self.keep = keep

    def iteration_files(self) -> list[Path]:
        if not self.root.is_dir():
            return []
        files = [p for p in self.root.iterdir() if _ITER_FILE.search(p.name)]
        return sorted(files, key=_iteration_of)

    def latest(self) -> Path | None:
        files = self.iteration_files()
        return files[-1] if files else None

    @property
    def best(self) -> Path:
        return self.root / "best.pt"

    def save(self, state: dict, is_best: bool) -> Path:
        path = self.root / f"iter_{state['iteration']:06d}.pt"
        save_checkpoint(path, state)
        if is_best:
            save_checkpoint(self.best, state)
        for old in self.iteration_files()[: -self.keep]:
            old.unlink(missing_ok=True)
        return path

    def save_best(self, state: dict) -> None:
        save_checkpoint(self.best, state)

    def drop_after(self, iteration: int) -> None:
        """On resume: checkpoints newer than the one resumed from belong to a lost future."""
        for p in self.iteration_files():
            if _iteration_of(p) > iteration:
                p.unlink()


def resolve_checkpoint(run_dir: str | Path, which: str = "last") -> Path:
    """``last`` / ``best`` / a file path -> the checkpoint file, or HetmarlError."""
    run_dir = Path(run_dir)
    if which not in ("last", "best"):
        return Path(which)
    if not run_dir.is_dir():
        raise HetmarlError(f"run directory {str(run_dir)!r} does not exist")
    ckpts = CheckpointDir(run_dir, keep=1)
    path = ckpts.latest() if which == "last" else ckpts.best
    if path is None or not path.is_file():
        raise HetmarlError(f"run directory {str(run_dir)!r} has no {which} checkpoint (checkpoints/ is empty)")
    return path
