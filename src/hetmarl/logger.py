"""Per-iteration metrics: ``metrics.csv`` (one row per iteration), TensorBoard events and,
optionally, a Weights & Biases run."""

from __future__ import annotations

import csv
import io
import math
import os
import secrets
import socket
import threading
from pathlib import Path
from urllib.parse import urlparse

from hetmarl.checkpoint import atomic_write_text
from hetmarl.errors import HetmarlError

WANDB_URL = "https://api.wandb.ai"
# Deciding online vs offline must never stall a training start, even on a machine whose DNS hangs.
WANDB_PROBE_SECONDS = 2.0


def read_metrics(path: str | Path) -> list[dict[str, float]]:
    """Rows of a metrics.csv as dicts of floats (empty cells become NaN); damage is one line."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            text = f.read()
        rows = list(csv.DictReader(io.StringIO(text)))
    except UnicodeDecodeError:
        raise HetmarlError(f"{str(path)!r} is not a text file (not valid UTF-8)") from None
    except (OSError, csv.Error) as err:
        raise HetmarlError(f"{str(path)!r} cannot be read as CSV: {err}".splitlines()[0]) from None
    # The logger writes whole lines only: a last line without its newline was cut short, and a
    # cut inside the last number would otherwise read as a wrong but valid value.
    if text and not text.endswith("\n"):
        raise HetmarlError(f"{str(path)!r} is cut short: its last line has no newline (a truncated file)")
    parsed = []
    for line, row in enumerate(rows, start=2):
        if None in row or any(v is None for v in row.values()):
            raise HetmarlError(f"{str(path)!r} line {line}: the row has a different number of cells than the header")
        try:
            parsed.append({k: (float(v) if v != "" else math.nan) for k, v in row.items()})
        except ValueError:
            raise HetmarlError(f"{str(path)!r} line {line}: a cell is not a number") from None
    if parsed and "iteration" not in parsed[0]:
        raise HetmarlError(f"{str(path)!r} has no iteration column: not a hetmarl metrics file")
    return parsed


class MetricsLogger:
    """Every row goes to metrics.csv; TensorBoard and W&B (``wandb``: a project name) when asked for."""

    def __init__(
        self,
        run_dir: Path,
        resume_iteration: int | None = None,
        tensorboard: bool = True,
        wandb: str | None = None,
        config: dict | None = None,
    ):
        """``config``: the run's config as a dict, recorded with the W&B run."""
        # First: a W&B that cannot start (not installed, not logged in) must leave the files as they were.
        resumed = resume_iteration is not None
        self.wandb = WandbSink(Path(run_dir), wandb, resumed, config or {}) if wandb is not None else None
        self.path = Path(run_dir) / "metrics.csv"
        self.columns: list[str] | None = None
        if resume_iteration is not None and self.path.is_file():
            # Keep exactly the rows the checkpoint knows about; later ones are recomputed.
            rows = [r for r in read_metrics(self.path) if r["iteration"] <= resume_iteration]
            self.columns = list(rows[0]) if rows else None
            atomic_write_text(self.path, self._render(rows) if rows else "")
        elif resume_iteration is None:
            atomic_write_text(self.path, "")
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = resume_iteration + 1 if resume_iteration is not None else None
            self.writer = SummaryWriter(log_dir=str(Path(run_dir) / "tensorboard"), purge_step=purge)

    def _render(self, rows: list[dict]) -> str:
        assert self.columns is not None, "columns come from the rows kept"
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.columns, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in rows:
            r = {**r, "iteration": int(r["iteration"])}
            w.writerow({k: _fmt(r.get(k, math.nan)) for k in self.columns})
        return buf.getvalue()

    def log(self, iteration: int, metrics: dict[str, float]) -> None:
        row = {"iteration": iteration, **metrics}
        new_file = self.columns is None
        if self.columns is None:
            self.columns = list(row)
        columns = self.columns
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
            if new_file:
                w.writeheader()
            w.writerow({k: _fmt(row.get(k, math.nan)) for k in columns})
        if self.writer is not None:
            for k, v in _scalars(metrics).items():
                self.writer.add_scalar(k, v, iteration)
            self.writer.flush()
        if self.wandb is not None:
            self.wandb.log(iteration, metrics)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.wandb is not None:
            self.wandb.close()


class WandbSink:
    """One W&B run per run directory, its files in RUN/wandb/. The run id is kept in RUN/wandb/run_id
    so that a resumed training continues the same W&B run instead of starting a new one."""

    def __init__(self, run_dir: Path, project: str, resumed: bool, config: dict):
        wandb = _import_wandb()
        root = run_dir / "wandb"
        root.mkdir(exist_ok=True)
        try:
            self.run = wandb.init(
                project=project,
                name=run_dir.name,
                id=_wandb_run_id(root / "run_id", resumed),
                resume="allow",
                dir=str(run_dir),  # wandb adds the wandb/ level itself
                config=config,
                mode=_wandb_mode(),
            )
        except wandb.errors.Error as err:  # e.g. not logged in and no terminal to ask on
            why = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise HetmarlError(f"train.wandb={project!r}: W&B did not start ({why}); run `wandb login` or set WANDB_MODE=offline") from None

    def log(self, iteration: int, metrics: dict[str, float]) -> None:
        self.run.log(_scalars(metrics), step=iteration)

    def close(self) -> None:
        self.run.finish()


def _import_wandb():
    try:
        import wandb
    except ImportError:
        raise HetmarlError("train.wandb is set but wandb is not installed: pip install 'hetmarl[wandb]'") from None
    return wandb


def _wandb_run_id(path: Path, resumed: bool) -> str:
    if resumed and path.is_file():
        return path.read_text().strip()
    run_id = secrets.token_hex(6)  # W&B ids: lowercase letters and digits
    atomic_write_text(path, run_id + "\n")
    return run_id


def _wandb_mode() -> str | None:
    """None (wandb reads WANDB_MODE itself) when the user chose; else online only if W&B is reachable."""
    if os.environ.get("WANDB_MODE"):
        return None
    url = urlparse(os.environ.get("WANDB_BASE_URL") or WANDB_URL)
    port = url.port or (443 if url.scheme == "https" else 80)
    reached: list[bool] = []

    def probe() -> None:
        try:
            socket.create_connection((url.hostname, port), timeout=WANDB_PROBE_SECONDS).close()
            reached.append(True)
        except (OSError, UnicodeError):
            pass

    # A daemon thread bounds the DNS lookup too, which create_connection's timeout does not cover.
    thread = threading.Thread(target=probe, daemon=True)
    thread.start()
    thread.join(WANDB_PROBE_SECONDS)
    return "online" if reached else "offline"


def _scalars(metrics: dict[str, float]) -> dict[str, float]:
    """The finite numbers of a row (TensorBoard and W&B get no NaN placeholders)."""
    return {k: v for k, v in metrics.items() if isinstance(v, (int, float)) and math.isfinite(v)}


def _fmt(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def progress_bar(total: int, start: int, desc: str):
    """The terminal progress bar of a training: iterations done of ``total``."""
    from tqdm import tqdm

    return tqdm(total=total, initial=start, desc=desc, unit="it", dynamic_ncols=True)


def progress_postfix(m: dict[str, float]) -> str:
    """The figures a progress bar shows after an iteration: frames/s, reward and success."""
    success = "" if math.isnan(m["rollout/success"]) else f" success={m['rollout/success']:.2f}"
    return f"fps={m['time/fps']:.0f} reward={m['rollout/reward_mean']:.3f}{success}"
