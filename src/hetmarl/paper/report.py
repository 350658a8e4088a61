"""``hetmarl reproduce NAME --scale smoke|quick|cpu|paper|FILE.yaml``: one command per figure of the paper.

Each figure (``hetmarl.paper.figures``) trains what it needs through the sweep engine (so runs
are resumable, shared between figures with the same training, and can go to Ray), analyses the
runs with the functions the CLI exposes, plots, and judges the paper's claims with the pure
verdict functions of ``hetmarl.analysis.verdicts``. This module runs it and writes
``OUT/SCALE/NAME/report.md``: the exact command, machine and wall time; the scenarios and
settings used and where they depart from the paper; training progress in frames and gradient
steps beside the paper's; and the claims table, where a claim whose premise failed reads
"inconclusive — REASON", never "yes".

Scales are data (``hetmarl/paper/scales/*.yaml``): ``smoke`` trains for seconds (the tests use
it; its numbers mean nothing), ``quick`` fits a 2-core laptop, ``cpu`` runs the paper's iteration counts where
a run fits about two hours on 2 cores (resuming across sittings), ``paper`` uses the paper's batch
sizes, seeds and iteration counts; a copy of one, changed, runs with ``--scale FILE.yaml``.
"""

from __future__ import annotations

import os
import platform
import shlex
import sys
import time
from pathlib import Path

import torch

from hetmarl.analysis import run_config
from hetmarl.analysis.budget import at_iteration, count, describe, over, paper_budget, run_budget
from hetmarl.checkpoint import atomic_write_text
from hetmarl.envs import spec_for
from hetmarl.errors import HetmarlError
from hetmarl.machine import cpu_name
from hetmarl.paper.context import Context
from hetmarl.paper.figures import FIGURES
from hetmarl.paper.peer import peer_lines
from hetmarl.paper.preset_comparison import preset_lines
from hetmarl.paper.scales import load_scale
from hetmarl.paper.settings import FIGURE_NOTES, PAPER_TRAINED, SCENARIO_NOTES
from hetmarl.rundir import RunDir
from hetmarl.threads import sigint_armed
from hetmarl.training.sizing import num_envs_for


# ----------------------------------------------------------------------------- entry point
def reproduce(name: str, scale: str = "quick", out: str | Path = "reproduce", workers: int | None = None, ray: str | None = None) -> Path:
    if name not in FIGURES:
        raise HetmarlError(f"unknown figure {name!r}; choose one of: {', '.join(FIGURES)}")
    plan = load_scale(scale)
    fig_dir = Path(out) / plan.name / name
    fig_dir.mkdir(parents=True, exist_ok=True)
    ctx = Context(name, plan, fig_dir, workers, ray)
    start = time.perf_counter()
    with sigint_armed():  # its trainings and evaluations stop on kill -INT, also when started with &
        FIGURES[name][0](ctx)
    wall = time.perf_counter() - start
    return write_report(ctx, wall)


def write_report(ctx: Context, wall: float) -> Path:
    title = FIGURES[ctx.name][1]
    command = (
        "hetmarl " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        if sys.argv[1:2] == ["reproduce"]
        else (f"hetmarl reproduce {ctx.name} --scale {ctx.scale.name}")
    )
    lines = [
        f"# {title} — `{ctx.scale.name}` scale",
        "",
        f"Command: `{command}`  ",
        f"Machine: {cpu_name()}, {_cores()} cores, torch {torch.__version__}, Python {platform.python_version()}  ",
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
    if not ctx.scale.judged:
        lines += [f"The `{ctx.scale.name}` scale ({ctx.scale.description}) checks the pipeline: its numbers are not judged.", ""]
    if ctx.notes:
        lines += ["## Notes", "", *(f"- {n}" for n in ctx.notes), ""]
    out_root, scenarios = ctx.out.parent.parent, list(ctx.trained)
    lines += side_section(
        "The peer on the same tasks",
        "BenchMARL's IPPO with its GNN model, trained side by side with hetmarl on the same scenario, kwargs, "
        "frames per iteration and PPO settings (`benchmarks/vs_peer.py`); each line names the settings in which "
        "that comparison differs from this report's runs:",
        peer_lines(out_root, {s: RunDir(dirs[0]).config for s, dirs in ctx.trained.items()}),
    )
    lines += side_section(
        "Other presets on the same tasks",
        "The same scenario and model trained with other presets side by side, two at a time, one thread each "
        "(`benchmarks/preset_choice.py`): when each batch's success first held the threshold, in iterations, "
        "frames and training seconds.",
        preset_lines(out_root, scenarios),
    )
    lines += ["## Figures", ""]
    for caption, path in ctx.figures:
        lines += [f"**{caption}**", "", f"![{caption}]({path})", ""]
    per_scenario = "; ".join(
        f"`{s}` {RunDir(dirs[0]).config.train.iterations} iterations, seeds {ctx.scale.plan(s).seeds}" for s, dirs in ctx.trained.items()
    )
    lines += [
        "## How the runs were trained",
        "",
        f"Scale `{ctx.scale.name}` ({ctx.scale.source}): preset `{ctx.scale.preset}`; {per_scenario or 'no training'}. "
        "The training runs are in `../runs/` (config.yaml, metrics.csv and checkpoints of each); "
        "`hetmarl.paper.settings` names the scenario of each figure.",
        "",
    ]
    report = ctx.out / "report.md"
    atomic_write_text(report, "\n".join(lines))
    return report


def side_section(title: str, intro: str, found: list[str]) -> list[str]:
    """A report section of results measured beside the report's runs; nothing when none was found."""
    return ["## " + title, "", intro, "", *found, ""] if found else []


def settings_lines(ctx: Context) -> list[str]:
    """Per scenario: what the runs' config.yaml says, then how it departs from the paper."""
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
            f"{scale_overrides(ctx, scenario)}: batch {count(cfg.ppo.batch_size)} "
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
        levels = ", ".join(f"{s:g}" for s in ctx.scale.training_noise)
        lines.append(f"- {FIGURE_NOTES[ctx.name].format(levels=levels)}")
    return lines


def scale_overrides(ctx: Context, scenario: str) -> str:
    """The config keys the scale sets for ``scenario`` beyond its iteration budget, named so a
    reader sees each departure from the preset (a scale file's ``set``, global or per scenario)."""
    keys = {k: v for k, v in ctx.scale.overrides(scenario).items() if k != "train.iterations"}
    if not keys:
        return ""
    return f" with the {ctx.scale.name} scale's overrides " + ", ".join(f"`{k}={v}`" for k, v in sorted(keys.items()))


def progress_lines(ctx: Context) -> list[str]:
    """Per scenario: one iteration here and in the paper, and how far the runs trained, in frames."""
    lines = []
    for scenario, dirs in ctx.trained.items():
        ours, paper = run_budget(run_config(dirs[0])), paper_budget(scenario)
        trained = max((rows[-1]["iteration"] for d in dirs if (rows := RunDir(d).metrics())), default=0)
        paper_trained = PAPER_TRAINED.get(scenario)
        theirs = f"; the paper trained {over(paper_trained, paper, approx=True)}" if paper_trained else ""
        lines += [
            f"- `{scenario}`, per iteration: here {describe(ours)}; in the paper ({paper.source}) {describe(paper, approx=True)}.",
            f"  These runs trained to {at_iteration(trained, ours)}{theirs}.",
        ]
    return lines + [f"- {p}" for p in ctx.progress]


def training_minutes(run_dirs: list[Path]) -> float:
    """Sum over runs of their training wall time (collection + updates), from metrics.csv."""
    total = 0.0
    for d in run_dirs:
        rows = RunDir(d).metrics()
        total += rows[-1]["time/elapsed_s"] if rows else 0.0
    return total / 60


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1
