"""``hetmarl reproduce NAME --scale smoke|quick|paper``: one command per figure of the paper.

Each figure (``hetmarl.paper_figures``) trains what it needs through the sweep engine (so runs
are resumable, shared between figures with the same training, and can go to Ray), analyses the
runs with the functions the CLI exposes, plots, and judges the paper's claims with the pure
verdict functions of ``hetmarl.analysis.verdicts``. This module runs it and writes
``OUT/SCALE/NAME/report.md``: the exact command, machine and wall time; the scenarios and
settings used and where they depart from the paper; training progress in frames and gradient
steps beside the paper's; and the claims table, where a claim whose premise failed reads
"inconclusive — REASON", never "yes".

Scales (``hetmarl.paper_settings``): ``smoke`` trains for seconds (the tests use it; its numbers
mean nothing), ``quick`` fits a 2-core laptop, ``paper`` uses the paper's batch sizes, seeds and
iteration counts.
"""

from __future__ import annotations

import os
import platform
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from hetmarl.analysis.verdicts import Verdict
from hetmarl.errors import HetmarlError
from hetmarl.paper_figures import FIGURES
from hetmarl.paper_settings import (
    FIGURE_NOTES,
    ITERATIONS,
    PAPER_SCALE_SET,
    PAPER_TRAINED,
    SCALES,
    SCENARIO_NOTES,
    SEEDS,
    SMOKE_SET,
    TRAINING_NOISE,
)

__all__ = ["FIGURES", "SCALES", "Claim", "Context", "reproduce", "write_report"]


@dataclass
class Claim:
    claim: str
    paper: str
    measured: str
    verdict: Verdict
    """As judged from the numbers; the report shows "n/a (smoke)" at the smoke scale."""
    judged: bool = True

    @property
    def label(self) -> str:
        return self.verdict.label if self.judged else self.verdict.not_judged("smoke").label


@dataclass
class Context:
    name: str
    scale: str
    out: Path
    workers: int | None
    ray: str | None
    figures: list[tuple[str, str]] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    progress: list[str] = field(default_factory=list)
    """Milestones in frames and gradient steps beside the paper's (added by the figures)."""
    run_dirs: list[Path] = field(default_factory=list)
    trained: dict[str, list[Path]] = field(default_factory=dict)
    """Run dirs per scenario, for the settings and progress sections."""

    @property
    def judged(self) -> bool:
        return self.scale != "smoke"

    def train(self, scenario: str, models: list[str], extra_grid: dict | None = None) -> list[Path]:
        """Train models x seeds (x extra grid) on a scenario through the sweep engine; run dirs."""
        from hetmarl.sweep import load_sweep, run_sweep

        preset = "paper" if self.scale == "paper" else "fast"
        if self.scale == "smoke":
            overrides = dict(SMOKE_SET)
        else:
            overrides = {"train.iterations": ITERATIONS[self.scale][scenario]}
            if self.scale == "paper":
                overrides.update(PAPER_SCALE_SET.get(scenario, {}))
        grid = {"model.name": models, **(extra_grid or {})}
        tag = "-".join([scenario, *(k.split(".")[-1] for k in (extra_grid or {}))])
        spec = load_sweep(
            {"name": tag, "scenario": scenario, "preset": preset, "set": overrides, "grid": grid, "seeds": SEEDS[self.scale][scenario]}
        )
        # Runs live beside the figures, shared by every figure of this scale (fig5 reuses fig3/fig4).
        sweep_dir = self.out.parent / "runs" / tag
        outcomes = run_sweep(spec, out_dir=sweep_dir, workers=self.workers, ray=self.ray)
        failed = [o for o in outcomes if o.status == "failed"]
        if failed:
            raise HetmarlError(f"{len(failed)} training run(s) failed, e.g. {failed[0].run_dir}: {failed[0].error}")
        # Relative to where the command runs, so reports and CSVs name no machine-specific paths.
        dirs = [Path(os.path.relpath(o.run_dir)) for o in outcomes]
        self.run_dirs += [d for d in dirs if d not in self.run_dirs]
        known = self.trained.setdefault(scenario, [])
        known += [d for d in dirs if d not in known]
        return dirs

    def claim(self, claim: str, paper: str, measured: str, verdict: Verdict) -> None:
        self.claims.append(Claim(claim, paper, measured, verdict, self.judged))


# ----------------------------------------------------------------------------- entry point
def reproduce(name: str, scale: str = "quick", out: str | Path = "reproduce", workers: int | None = None, ray: str | None = None) -> Path:
    if name not in FIGURES:
        raise HetmarlError(f"unknown figure {name!r}; choose one of: {', '.join(FIGURES)}")
    if scale not in SCALES:
        raise HetmarlError(f"--scale {scale!r} is not valid; choose one of: {', '.join(SCALES)}")
    fig_dir = Path(out) / scale / name
    fig_dir.mkdir(parents=True, exist_ok=True)
    ctx = Context(name, scale, fig_dir, workers, ray)
    start = time.perf_counter()
    FIGURES[name][0](ctx)
    wall = time.perf_counter() - start
    return write_report(ctx, wall)


def write_report(ctx: Context, wall: float) -> Path:
    from hetmarl.checkpoint import atomic_write_text

    title = FIGURES[ctx.name][1]
    command = (
        "hetmarl " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        if sys.argv[1:2] == ["reproduce"]
        else (f"hetmarl reproduce {ctx.name} --scale {ctx.scale}")
    )
    lines = [
        f"# {title} — `{ctx.scale}` scale",
        "",
        f"Command: `{command}`  ",
        f"Machine: {_cpu_name()}, {_cores()} cores, torch {torch.__version__}, Python {platform.python_version()}  ",
        f"Wall time of this command: {wall / 60:.1f} min. Training time of the {len(ctx.run_dirs)} runs it used: "
        f"{training_minutes(ctx.run_dirs):.1f} min in all (runs already in the runs directory are reused, not retrained)",
        "",
        "## Settings and departures from the paper",
        "",
        *settings_lines(ctx),
        "",
        "## Training progress against the paper (frames and gradient steps)",
        "",
        *progress_lines(ctx),
        "",
        "## Paper claims and what this run measured",
        "",
        "| claim | paper | measured | reproduced? | criterion |",
        "|---|---|---|---|---|",
        *(f"| {c.claim} | {c.paper} | {c.measured} | {c.label} | {c.verdict.criterion} |" for c in ctx.claims),
        "",
        "A claim about brittleness or pace is judged only when its premise holds (the criterion names it); "
        "otherwise it reads *inconclusive* with the premise that failed.",
        "",
    ]
    if ctx.scale == "smoke":
        lines += ["Smoke scale trains for a few iterations only: it checks the pipeline, its numbers mean nothing.", ""]
    if ctx.notes:
        lines += ["## Notes", "", *(f"- {n}" for n in ctx.notes), ""]
    lines += ["## Figures", ""]
    for caption, path in ctx.figures:
        lines += [f"**{caption}**", "", f"![{caption}]({path})", ""]
    iterations = ITERATIONS.get(ctx.scale, {})
    per_scenario = "; ".join(
        f"`{s}` {iterations.get(s, SMOKE_SET['train.iterations'])} iterations, seeds {SEEDS[ctx.scale][s]}" for s in ctx.trained
    )
    lines += [
        "## How the runs were trained",
        "",
        f"Scale `{ctx.scale}`: preset `{'paper' if ctx.scale == 'paper' else 'fast'}`; {per_scenario or 'no training'}. "
        "The training runs are in `../runs/` (config.yaml, metrics.csv and checkpoints of each); "
        "`hetmarl.paper_settings` holds the scale tables and the scenario of each figure.",
        "",
    ]
    path = ctx.out / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path


def settings_lines(ctx: Context) -> list[str]:
    """Per scenario: what the runs' config.yaml says, then how it departs from the paper."""
    from hetmarl.analysis import run_config
    from hetmarl.analysis.budget import count
    from hetmarl.envs import spec_for
    from hetmarl.train import num_envs_for

    lines = []
    for scenario, dirs in ctx.trained.items():
        cfgs = [run_config(d) for d in dirs]
        cfg = cfgs[0]
        noise = sorted({float(c.env.obs_noise or 0.0) for c in cfgs})
        kwargs = ", ".join(f"{k}={v}" for k, v in sorted(cfg.env.kwargs.items())) or "none"
        own_pos = getattr(cfg.env, "pos_node_feature", None)
        own_pos = getattr(spec_for(scenario), "pos_node_feature", False) if own_pos is None else own_pos
        lines.append(
            f"- **`{scenario}`** ({len(dirs)} runs): kwargs {kwargs} (VMAS defaults otherwise); {cfg.env.max_steps}-step episodes; "
            f"training observation noise {', '.join(f'{s:g}' for s in noise)}; own position in the node features "
            f"{'on' if own_pos else 'off'}. Preset `{cfg.preset}`"
            f"{' with smoke overrides' if ctx.scale == 'smoke' else ''}: batch {count(cfg.ppo.batch_size)} "
            f"({num_envs_for(cfg)} environments × {cfg.env.max_steps} steps), minibatch {count(cfg.ppo.minibatch_size)}, "
            f"{cfg.ppo.epochs} pass{'es' * (cfg.ppo.epochs != 1)}, lr {cfg.ppo.lr:g}, entropy {cfg.ppo.entropy_coeff:g}; "
            f"model width {cfg.model.hidden}, "
            f"{cfg.model.activation}."
        )
        if scenario in SCENARIO_NOTES:
            lines.append(f"  Departure: {SCENARIO_NOTES[scenario]}")
        # The scenario's built-in defaults and why they differ from VMAS 1.5.2's (hetmarl scenarios).
        lines += [f"  - {d}" for d in getattr(spec_for(scenario), "departures", ())]
    if ctx.name in FIGURE_NOTES:
        levels = ", ".join(f"{s:g}" for s in TRAINING_NOISE[ctx.scale])
        lines.append(f"- {FIGURE_NOTES[ctx.name].format(levels=levels)}")
    return lines


def progress_lines(ctx: Context) -> list[str]:
    """Per scenario: one iteration here and in the paper, and how far the runs trained, in frames."""
    from hetmarl.analysis import run_config
    from hetmarl.analysis.budget import at_iteration, describe, over, paper_budget, run_budget
    from hetmarl.logger import read_metrics

    lines = []
    for scenario, dirs in ctx.trained.items():
        ours, paper = run_budget(run_config(dirs[0])), paper_budget(scenario)
        trained = max((rows[-1]["iteration"] for d in dirs if (rows := read_metrics(d / "metrics.csv"))), default=0)
        paper_trained = PAPER_TRAINED.get(scenario)
        theirs = f"; the paper trained {over(paper_trained, paper, approx=True)}" if paper_trained else ""
        lines += [
            f"- `{scenario}`, per iteration: here {describe(ours)}; in the paper ({paper.source}) {describe(paper, approx=True)}.",
            f"  These runs trained to {at_iteration(trained, ours)}{theirs}.",
        ]
    return lines + [f"- {p}" for p in ctx.progress]


def training_minutes(run_dirs: list[Path]) -> float:
    """Sum over runs of their training wall time (collection + updates), from metrics.csv."""
    from hetmarl.logger import read_metrics

    total = 0.0
    for d in run_dirs:
        rows = read_metrics(d / "metrics.csv")
        total += rows[-1]["time/elapsed_s"] if rows else 0.0
    return total / 60


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} ({platform.machine()})"
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1
