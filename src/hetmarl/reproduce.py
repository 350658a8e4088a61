"""``hetmarl reproduce NAME --scale smoke|quick|paper``: one command per figure of the paper.

Each figure trains what it needs through the sweep engine (so runs are resumable, shared
between figures with the same training, and can go to Ray), analyses the runs with the same
functions the CLI exposes, plots, and writes ``OUT/NAME/report.md``: the figures, a table of
measured numbers beside the paper's claims (with the criterion each verdict uses), the exact
command, the machine and the wall time.

Scales: ``smoke`` trains for seconds (the tests use it; its numbers mean nothing), ``quick``
fits a 2-core laptop, ``paper`` uses the paper's batch sizes, seeds and iteration counts.
"""

from __future__ import annotations

import math
import os
import platform
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from hetmarl.errors import HetmarlError

SCALES = ("smoke", "quick", "paper")

# Training per scale: preset, extra overrides, seeds, iterations per scenario.
# Smoke: two iterations of two 50-step episodes, whatever the scenario.
SMOKE_SET = {"env.max_steps": 50, "ppo.batch_size": 100, "ppo.minibatch_size": 50, "ppo.epochs": 1, "train.iterations": 2}
ITERATIONS = {
    "quick": {"het_mass": 40, "give_way": 60, "joint_passage_size": 100, "joint_passage": 60},
    "paper": {"het_mass": 300, "give_way": 400, "joint_passage_size": 800, "joint_passage": 1000},
}
SEEDS = {
    "smoke": {"het_mass": [0], "give_way": [0], "joint_passage_size": [0], "joint_passage": [0]},
    "quick": {"het_mass": [0], "give_way": [0, 1], "joint_passage_size": [0], "joint_passage": [0]},
    "paper": {"het_mass": [0], "give_way": list(range(10)), "joint_passage_size": list(range(4)), "joint_passage": list(range(5))},
}
TRAINING_NOISE = {"smoke": [0.0, 0.2], "quick": [0.0, 0.2], "paper": [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3]}
NOISE_LEVELS = {"smoke": (0.0, 2.0, 3), "quick": (0.0, 2.0, 9), "paper": (0.0, 2.0, 50)}
EPISODES = {"smoke": 4, "quick": 50, "paper": 100}
DEPLOY_RUNS = {"smoke": 2, "quick": 10, "paper": 10}
DEPLOY_SECONDS = {"smoke": 3.0, "quick": 60.0, "paper": 60.0}


@dataclass
class Claim:
    claim: str
    paper: str
    measured: str
    holds: bool | None
    """None when the scale cannot judge it (smoke)."""
    criterion: str


@dataclass
class Context:
    name: str
    scale: str
    out: Path
    workers: int | None
    ray: str | None
    commands: list[str] = field(default_factory=list)
    figures: list[tuple[str, str]] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    run_dirs: list[Path] = field(default_factory=list)

    @property
    def judged(self) -> bool:
        return self.scale != "smoke"

    def train(self, scenario: str, models: list[str], extra_grid: dict | None = None) -> list[Path]:
        """Train models x seeds (x extra grid) on a scenario through the sweep engine; run dirs."""
        from hetmarl.sweep import load_sweep, run_sweep

        preset = "paper" if self.scale == "paper" else "fast"
        overrides: dict = {}
        if self.scale == "smoke":
            overrides = dict(SMOKE_SET)
        else:
            overrides = {"train.iterations": ITERATIONS[self.scale][scenario]}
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
        return dirs

    def claim(self, claim: str, paper: str, measured: str, holds: bool, criterion: str) -> None:
        self.claims.append(Claim(claim, paper, measured, holds if self.judged else None, criterion))


def runs_by_model(run_dirs: list[Path]) -> dict[str, list[Path]]:
    from hetmarl.analysis import run_config

    groups: dict[str, list[Path]] = {}
    for d in run_dirs:
        groups.setdefault(run_config(d).model.name, []).append(d)
    return groups


# ----------------------------------------------------------------------------- figures
def fig3_vector_field(ctx: Context) -> None:
    from hetmarl.analysis import vector_fields
    from hetmarl.evaluate import evaluate
    from hetmarl.plots import plot_vector_fields

    runs = ctx.train("het_mass", ["gppo", "hetgppo"])
    by_model = runs_by_model(runs)
    order = [by_model["gppo"][0], by_model["hetgppo"][0]]
    fields = vector_fields(order, noise=0.3)
    plot_vector_fields(fields, ctx.out / "vector_fields.png", noise=0.3)
    ctx.figures.append(("Vector fields of the learned policies, without and with ±0.3 deployment noise", "vector_fields.png"))
    asym = {f.model: f.asymmetry for f in fields}
    ev = {
        (m, s): evaluate(d, EPISODES[ctx.scale], s, checkpoint="last")["reward_mean"]
        for m, d in zip(("gppo", "hetgppo"), order)
        for s in (0.0, 0.3)
    }
    ctx.claim(
        "GPPO's field is symmetric about v1 = v2",
        "symmetric (forced by parameter sharing)",
        f"asymmetry {asym['gppo']:.4f}",
        asym["gppo"] < 1e-3,
        "asymmetry < 0.001 (0 = symmetric; see docs/analysis.md)",
    )
    ctx.claim(
        "HetGPPO's field is not symmetric",
        "asymmetric (heavy agent still, light agent pushes)",
        f"asymmetry {asym['hetgppo']:.3f}",
        asym["hetgppo"] > 0.1,
        "asymmetry > 0.1",
    )
    light = light_agent_return(order[0], EPISODES[ctx.scale])
    for m in ("gppo", "hetgppo"):
        ctx.claim(
            f"{m} solves Scenario A without noise",
            "both models solve it",
            f"return {ev[m, 0.0]:.2f}; only the light agent pushing: {light:.2f}",
            ev[m, 0.0] >= 0.9 * light,
            "at least 90 % of the light-agent-only script's return on the same episodes",
        )
    drop = {m: ev[m, 0.0] - ev[m, 0.3] for m in ("gppo", "hetgppo")}
    ctx.claim(
        "±0.3 noise breaks GPPO but not HetGPPO",
        "GPPO rollouts fall on the wrong side of the diagonal; HetGPPO unaffected",
        f"return drop under noise: gppo {drop['gppo']:.2f}, hetgppo {drop['hetgppo']:.2f}",
        drop["gppo"] > 2 * max(drop["hetgppo"], 0.5),
        "GPPO's drop more than twice HetGPPO's (and > 1)",
    )


class LightAgentOnly(torch.nn.Module):
    """het_mass script: the light agent (index 1) pushes at full force, the heavy one rests."""

    def forward(self, obs):
        mean = torch.zeros(*obs.shape[:-1], 2)
        mean[..., 1, 0] = 1.0
        return mean, torch.zeros_like(mean), torch.zeros(obs.shape[:-1])


def light_agent_return(run_dir: Path, episodes: int) -> float:
    """The script's return on exactly the episodes ``hetmarl eval`` plays (same seeds, same masses)."""
    import dataclasses

    from hetmarl.analysis import run_config
    from hetmarl.evaluate import play

    cfg = run_config(run_dir)
    stats = play(dataclasses.replace(cfg.env, obs_noise=0.0), lambda env: LightAgentOnly(), episodes)
    return float(stats.returns.mean())


def fig4_give_way(ctx: Context) -> None:
    from hetmarl.plots import plot_training, training_curves

    runs = ctx.train("give_way", ["gppo", "hetgppo"])
    curves = training_curves(runs, metric="success")
    plot_training(curves, ctx.out / "give_way_success.png", "success", "iterations", "give_way")
    plot_training(training_curves(runs, metric="reward"), ctx.out / "give_way_reward.png", "reward", "iterations", "give_way")
    ctx.figures.append(("Training success rate on give_way, mean ± std across seeds", "give_way_success.png"))
    ctx.figures.append(("Training reward on give_way", "give_way_reward.png"))
    first = {m: first_reaching(c.x, c.mean, 0.9) for m, c in curves.items()}
    fmt = lambda it: f"iteration {it}" if it is not None else f"not within {int(curves['gppo'].x[-1])} iterations"  # noqa: E731
    ctx.claim(
        "HetGPPO solves give_way in about 20 iterations",
        "~20 iterations (paper preset)",
        f"mean success >= 0.9 at {fmt(first['hetgppo'])}",
        first["hetgppo"] is not None,
        "mean success across seeds reaches 0.9",
    )
    ctx.claim(
        "GPPO needs about 300 iterations",
        "~300 iterations",
        f"mean success >= 0.9 at {fmt(first['gppo'])}",
        first["gppo"] is None or (first["hetgppo"] is not None and first["gppo"] > 2 * first["hetgppo"]),
        "GPPO reaches 0.9 later than twice HetGPPO's iterations, or not at all",
    )
    ctx.notes.append(f"Final mean success: gppo {curves['gppo'].mean[-1]:.2f}, hetgppo {curves['hetgppo'].mean[-1]:.2f}.")


def fig5_noise(ctx: Context) -> None:
    from hetmarl.analysis import noise_sweep
    from hetmarl.analysis.noise_sweep import write_csv
    from hetmarl.plots import plot_noise_sweep

    start, stop, n = NOISE_LEVELS[ctx.scale]
    levels = [start + (stop - start) * i / max(n - 1, 1) for i in range(n)]
    high = [s for s in levels if s >= 1.0]
    for scenario, label in (("het_mass", "Scenario A"), ("give_way", "Scenario B")):
        runs = ctx.train(scenario, ["gppo", "hetgppo"])
        if ctx.scale != "paper":  # one run per model: evaluations dominate the wall time here
            runs = [ds[0] for ds in runs_by_model(runs).values()]
        sweep = noise_sweep(runs, levels, EPISODES[ctx.scale], strict=False)
        if not sweep.normalisable:
            ctx.notes.append(
                f"{scenario}: no run beat the random team without noise (best {sweep.r_best:.3f}, random "
                f"{sweep.r_random:.3f}), so the normalised reward is undefined (NaN) at this scale."
            )
        plot_noise_sweep(sweep, ctx.out / f"noise_{scenario}.png")
        write_csv(sweep, ctx.out / f"noise_{scenario}.csv")
        ctx.figures.append((f"{label} ({scenario}): normalised reward under deployment noise", f"noise_{scenario}.png"))
        rows = sweep.rows

        def at(m, key, levels_=high, rows=rows):
            return _mean([r[key] for r in rows if r["model"] == m and r["noise"] in levels_])

        for m in ("gppo", "hetgppo"):
            ctx.notes.append(
                f"{scenario} {m}: normalised reward {at(m, 'normalised_mean', [0.0]):.2f} at noise 0, "
                f"{at(m, 'normalised_mean'):.2f} averaged over noise >= 1"
                + (f"; success {at(m, 'success'):.2f} over noise >= 1" if scenario == "give_way" else "")
            )
        ctx.claim(
            f"{label}: HetGPPO degrades less than GPPO under noise",
            "homogeneous teams lose the task quickly or degrade rapidly",
            f"normalised reward over noise >= 1: gppo {at('gppo', 'normalised_mean'):.2f}, hetgppo {at('hetgppo', 'normalised_mean'):.2f}",
            at("hetgppo", "normalised_mean") > at("gppo", "normalised_mean"),
            "HetGPPO's mean normalised reward over noise >= 1 above GPPO's",
        )
        if scenario == "give_way":
            ctx.claim(
                "give_way: HetGPPO still completes the task ~20 % of the time at high noise",
                "~20 %",
                f"hetgppo success {at('hetgppo', 'success'):.2f}, gppo {at('gppo', 'success'):.2f} (noise >= 1)",
                0.1 <= at("hetgppo", "success") and at("hetgppo", "success") > at("gppo", "success"),
                "HetGPPO success over noise >= 1 at least 0.1 and above GPPO's",
            )


def fig6_passage_size(ctx: Context) -> None:
    from hetmarl.analysis.training_noise import final_success
    from hetmarl.plots import plot_training, training_curves

    runs = ctx.train("joint_passage_size", ["gppo", "hetgppo"])
    curves = training_curves(runs, metric="success")
    plot_training(curves, ctx.out / "passage_size_success.png", "success", "iterations", "joint_passage_size")
    ctx.figures.append(("Training success rate on joint_passage_size", "passage_size_success.png"))
    final = {m: _mean([final_success(d) for d in ds]) for m, ds in runs_by_model(runs).items()}
    best = {m: float(max(c.mean)) for m, c in curves.items()}
    ctx.claim(
        "HetGPPO learns to cross the passage",
        "HetGPPO succeeds",
        f"hetgppo success over the last 5 iterations {final['hetgppo']:.2f} (best iteration {best['hetgppo']:.2f})",
        final["hetgppo"] >= 0.5,
        "final success >= 0.5",
    )
    ctx.claim(
        "GPPO never crosses",
        "GPPO success 0",
        f"gppo success over the last 5 iterations {final['gppo']:.2f} (best iteration {best['gppo']:.2f})",
        best["gppo"] < 0.1,
        "GPPO's best iteration below 0.1",
    )
    ctx.notes.append(
        "Success is VMAS's `passed` signal (both robots across the wall), per environment; which gap each "
        "robot used is not measured here — render a run (`hetmarl render RUN --out x.gif`) to see it."
    )


def fig7_training_noise(ctx: Context) -> None:
    from hetmarl.analysis.training_noise import plot_success_by_noise, success_by_noise

    noise = TRAINING_NOISE[ctx.scale]
    runs = ctx.train("joint_passage", ["gppo", "hetgppo"], {"env.obs_noise": noise})
    rows = success_by_noise(runs)
    plot_success_by_noise(rows, ctx.out / "training_noise.png")
    ctx.figures.append(("Success after training against training observation noise (joint_passage)", "training_noise.png"))
    at = {(r["model"], r["obs_noise"]): r["success_mean"] for r in rows}
    s = 0.2
    ctx.claim(
        "Both models solve the task without noise",
        "both optimal at noise 0",
        f"gppo {at['gppo', 0.0]:.2f}, hetgppo {at['hetgppo', 0.0]:.2f}",
        min(at["gppo", 0.0], at["hetgppo", 0.0]) >= 0.8,
        "both >= 0.8",
    )
    ctx.claim(
        "At training noise 0.2 HetGPPO keeps > 80 % success, GPPO < 40 %",
        "HetGPPO > 0.8, GPPO < 0.4",
        f"hetgppo {at['hetgppo', s]:.2f}, gppo {at['gppo', s]:.2f}",
        at["hetgppo", s] > 0.8 and at["gppo", s] < 0.4,
        "exactly the paper's thresholds",
    )


def fig8_deployment(ctx: Context) -> None:
    from hetmarl.analysis.deployment import IDEAL, REAL_LIKE, deploy, plot_deployments

    runs = runs_by_model(ctx.train("give_way", ["gppo", "hetgppo"]))
    n = DEPLOY_RUNS[ctx.scale]
    seconds = DEPLOY_SECONDS[ctx.scale]
    deployments = [
        deploy(runs[m][0], c, runs=n, seconds=seconds, checkpoint="best") for c in (IDEAL, REAL_LIKE) for m in ("gppo", "hetgppo")
    ]
    plot_deployments(deployments, ctx.out / "deployment.png", seconds)
    ctx.figures.append(("Task completion over time, ideal vs real-like (delay 2 steps, velocity noise ±0.15)", "deployment.png"))
    done = {(d.model, d.conditions.name): d.completed_within(60.0) for d in deployments}
    fast = {(d.model, d.conditions.name): d.completed_within(15.0) for d in deployments}
    ctx.claim(
        "In simulation both models complete every run within 15 s",
        "10/10 within 15 s for both",
        f"gppo {fast['gppo', 'ideal']}/{n}, hetgppo {fast['hetgppo', 'ideal']}/{n} within 15 s "
        f"({done['gppo', 'ideal']}/{n} and {done['hetgppo', 'ideal']}/{n} within 60 s)",
        fast["gppo", "ideal"] == n and fast["hetgppo", "ideal"] == n,
        "all runs within 15 s",
    )
    ctx.claim(
        "Under real-world conditions GPPO fails often, HetGPPO does not",
        "GPPO 5/10 within 60 s, HetGPPO 10/10",
        f"gppo {done['gppo', 'real-like']}/{n}, hetgppo {done['hetgppo', 'real-like']}/{n} within 60 s",
        done["hetgppo", "real-like"] == n and done["gppo", "real-like"] < n,
        "HetGPPO all runs, GPPO fewer",
    )
    ctx.notes.append(
        "Real-like conditions: VMAS give_way `dt_delay=2` (two 50 ms steps of control delay) and U(-0.15, 0.15) "
        "noise on the velocity estimates, on top of the velocity controller the policies always run through."
    )


FIGURES = {
    "fig3-vector-field": (fig3_vector_field, "Fig. 3: vector fields of GPPO and HetGPPO on Scenario A (het_mass)"),
    "fig4-give-way": (fig4_give_way, "Fig. 4b: training on Scenario B (give_way)"),
    "fig5-noise": (fig5_noise, "Fig. 5: resilience to deployment noise"),
    "fig6-passage-size": (fig6_passage_size, "Fig. 6: passage with differently sized robots"),
    "fig7-training-noise": (fig7_training_noise, "Fig. 7: resilience to training noise (asymmetric package)"),
    "fig8-deployment": (fig8_deployment, "Fig. 8: real-world-like deployment of give_way"),
}


def first_reaching(x, values, threshold: float) -> int | None:
    for xi, v in zip(x, values):
        if v >= threshold:
            return int(xi)
    return None


def _mean(values) -> float:
    values = [v for v in values if v is not None and not math.isnan(v)]
    return sum(values) / len(values) if values else math.nan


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
    verdict = lambda c: "n/a (smoke)" if c.holds is None else ("yes" if c.holds else "**no**")  # noqa: E731
    lines = [
        f"# {title} — `{ctx.scale}` scale",
        "",
        f"Command: `{command}`  ",
        f"Machine: {_cpu_name()}, {_cores()} cores, torch {torch.__version__}, Python {platform.python_version()}  ",
        f"Wall time of this command: {wall / 60:.1f} min. Training time of the {len(ctx.run_dirs)} runs it used: "
        f"{training_minutes(ctx.run_dirs):.1f} min in all (runs already in the runs directory are reused, not retrained)",
        "",
        "## Paper claims and what this run measured",
        "",
        "| claim | paper | measured | reproduced? | criterion |",
        "|---|---|---|---|---|",
        *(f"| {c.claim} | {c.paper} | {c.measured} | {verdict(c)} | {c.criterion} |" for c in ctx.claims),
        "",
    ]
    if ctx.scale == "smoke":
        lines += ["Smoke scale trains for a few iterations only: it checks the pipeline, its numbers mean nothing.", ""]
    if ctx.notes:
        lines += ["## Notes", "", *(f"- {n}" for n in ctx.notes), ""]
    lines += ["## Figures", ""]
    for caption, path in ctx.figures:
        lines += [f"**{caption}**", "", f"![{caption}]({path})", ""]
    lines += [
        "## How the runs were trained",
        "",
        f"Scale `{ctx.scale}`: preset `{'paper' if ctx.scale == 'paper' else 'fast'}`; iterations per scenario "
        f"{ITERATIONS.get(ctx.scale, {'all': SMOKE_SET['train.iterations']})}; seeds {SEEDS[ctx.scale]}. "
        "The training runs are in `../runs/` "
        "(config.yaml, metrics.csv and checkpoints of each).",
        "",
    ]
    path = ctx.out / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path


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
