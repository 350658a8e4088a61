"""The paper's figures for ``hetmarl reproduce``: train (through the context), analyse, plot, judge.

Each function measures numbers with ``hetmarl.analysis`` and hands them to the pure verdict
functions of ``hetmarl.analysis.verdicts``, which check each claim's premise before the claim.
Scenarios come from ``hetmarl.paper.settings.FIGURE_SCENARIOS``; the report itself (settings,
training progress in frames and gradient steps, the claims table) is written by
``hetmarl.paper.report``.
"""

from __future__ import annotations

import math
from pathlib import Path

from hetmarl.analysis import reference_reward, run_config, vector_fields
from hetmarl.analysis import verdicts as V
from hetmarl.analysis.budget import at_iteration, count, over, paper_budget, run_budget
from hetmarl.analysis.deployment import IDEAL, REAL_LIKE, deploy
from hetmarl.analysis.noise_sweep import noise_sweep, write_csv
from hetmarl.analysis.training_curves import training_curves
from hetmarl.analysis.training_noise import final_mean, final_success, success_by_noise
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import evaluate
from hetmarl.paper.context import Context
from hetmarl.paper.settings import FIGURE_SCENARIOS, PAPER_ITERATIONS
from hetmarl.plots import plot_deployments, plot_noise_sweep, plot_success_by_noise, plot_training, plot_vector_fields

MODELS = ["gppo", "hetgppo"]


def runs_by_model(run_dirs: list[Path]) -> dict[str, list[Path]]:
    groups: dict[str, list[Path]] = {}
    for d in run_dirs:
        groups.setdefault(run_config(d).model.name, []).append(d)
    return groups


def first_reaching(x, values, threshold: float) -> int | None:
    for xi, v in zip(x, values):
        if v >= threshold:
            return int(xi)
    return None


def _mean(values) -> float:
    values = [v for v in values if v is not None and not math.isnan(v)]
    return sum(values) / len(values) if values else math.nan


def _f(v, digits: int = 2) -> str:
    return "n/a" if v is None or math.isnan(v) else f"{v:.{digits}f}"


# ----------------------------------------------------------------------------- Fig. 3
def fig3_vector_field(ctx: Context) -> None:
    (scenario,) = FIGURE_SCENARIOS[ctx.name]
    by_model = runs_by_model(ctx.train(scenario, MODELS))
    order = [by_model["gppo"][0], by_model["hetgppo"][0]]
    fields = vector_fields(order, noise=0.3)
    plot_vector_fields(fields, ctx.out / "vector_fields.png", noise=0.3)
    ctx.figures.append(("Vector fields of the learned policies, without and with ±0.3 deployment noise", "vector_fields.png"))
    asym = {f.model: f.asymmetry for f in fields}
    episodes = ctx.scale.episodes
    ret = {(m, s): evaluate(d, episodes, s, checkpoint="last")["reward_mean"] for m, d in zip(MODELS, order) for s in (0.0, 0.3)}
    reference = reference_reward(run_config(order[0]).env, episodes)
    if reference is None:
        raise HetmarlError(f"{scenario} has no scripted reference team; Fig. 3 normalises by one")
    ref, ref_name = reference
    ctx.notes.append(
        f"Returns are per-agent episode returns with mean actions over {episodes} episodes; reference = {ref_name}: {ref:.2f}."
    )
    ctx.claim(
        "GPPO's field is symmetric about v1 = v2",
        "symmetric (forced by parameter sharing)",
        f"asymmetry {asym['gppo']:.4f}",
        V.verdict_gppo_symmetric(asym["gppo"]),
    )
    ctx.claim(
        "HetGPPO's field is not symmetric",
        "asymmetric (heavy agent still, light agent pushes)",
        f"asymmetry {asym['hetgppo']:.3f}; HetGPPO return {ret['hetgppo', 0.0]:.2f} (script {ref:.2f})",
        V.verdict_hetgppo_asymmetric(asym["hetgppo"], ret["hetgppo", 0.0], ref),
    )
    for m in MODELS:
        ctx.claim(
            f"{m} solves Scenario A without noise",
            "both models solve it",
            f"return {ret[m, 0.0]:.2f}; only the light agent pushing: {ref:.2f}",
            V.verdict_solves(ret[m, 0.0], ref),
        )
    drop = {m: ret[m, 0.0] - ret[m, 0.3] for m in MODELS}
    ctx.claim(
        "±0.3 noise breaks GPPO but not HetGPPO",
        "GPPO rollouts fall on the wrong side of the diagonal; HetGPPO unaffected",
        f"return drop under noise: gppo {drop['gppo']:.2f}, hetgppo {drop['hetgppo']:.2f}",
        V.verdict_noise_breaks_gppo(ret["gppo", 0.0], ret["gppo", 0.3], ret["hetgppo", 0.0], ret["hetgppo", 0.3], ref),
    )


# ----------------------------------------------------------------------------- Fig. 4
def fig4_give_way(ctx: Context) -> None:
    (scenario,) = FIGURE_SCENARIOS[ctx.name]
    runs = ctx.train(scenario, MODELS)
    curves = training_curves(runs, metric="success")
    plot_training(curves, ctx.out / "give_way_success.png", "success", "iterations", scenario)
    plot_training(training_curves(runs, metric="reward"), ctx.out / "give_way_reward.png", "reward", "iterations", scenario)
    ctx.figures.append((f"Training success rate on {scenario}, mean ± std across seeds", "give_way_success.png"))
    ctx.figures.append((f"Training reward on {scenario}", "give_way_reward.png"))
    first = {m: first_reaching(c.x, c.mean, V.SUCCESS_LEVEL) for m, c in curves.items()}
    horizon = int(min(c.x[-1] for c in curves.values()))
    ours, paper = run_budget(run_config(runs[0])), paper_budget(scenario)
    paper_het, paper_gppo = PAPER_ITERATIONS["give_way_hetgppo_solved"], PAPER_ITERATIONS["give_way_gppo_solved"]

    def reached(m: str, paper_it: int) -> str:
        p = f"paper: ~{over(paper_it, paper, approx=True)}"
        it = first[m]
        if it is None:
            return f"{m} did not reach mean success {V.SUCCESS_LEVEL:g} by {at_iteration(horizon, ours)} ({p})"
        return f"{m} reached mean success {V.SUCCESS_LEVEL:g} at {at_iteration(it, ours)} ({p})"

    ctx.progress += [reached("hetgppo", paper_het), reached("gppo", paper_gppo)]
    frames = lambda it: None if it is None else ours.frames_at(it)  # noqa: E731

    def fmt(m: str) -> str:
        it = first[m]
        return (
            f"reached at iteration {it} ({count(ours.frames_at(it))} frames)" if it is not None else f"not reached in {horizon} iterations"
        )

    ctx.claim(
        "HetGPPO solves give_way in about 20 iterations",
        f"~{paper_het} iterations = {count(paper.frames_at(paper_het))} frames",
        f"mean success >= {V.SUCCESS_LEVEL:g} {fmt('hetgppo')}",
        V.verdict_hetgppo_learns_fast(frames(first["hetgppo"]), ours.frames_at(horizon), paper.frames_at(paper_het)),
    )
    ctx.claim(
        "GPPO needs about 300 iterations",
        f"~{paper_gppo} iterations = {count(paper.frames_at(paper_gppo))} frames",
        f"mean success >= {V.SUCCESS_LEVEL:g} {fmt('gppo')}",
        V.verdict_gppo_slower(first["hetgppo"], first["gppo"], horizon),
    )
    ctx.notes.append(f"Final mean success: gppo {curves['gppo'].mean[-1]:.2f}, hetgppo {curves['hetgppo'].mean[-1]:.2f}.")


# ----------------------------------------------------------------------------- Fig. 5
def fig5_noise(ctx: Context) -> None:
    start, stop, n = ctx.scale.noise_levels
    levels = [start + (stop - start) * i / max(n - 1, 1) for i in range(n)]
    high = [s for s in levels if s >= 1.0]
    for scenario, label in zip(FIGURE_SCENARIOS[ctx.name], ("Scenario A", "Scenario B")):
        runs = ctx.train(scenario, MODELS)
        if ctx.scale.preset != "paper":  # one run per model: evaluations dominate the wall time here
            runs = [ds[0] for ds in runs_by_model(runs).values()]
        sweep = noise_sweep(runs, levels, ctx.scale.episodes, strict=False, deterministic=False)
        plot_noise_sweep(sweep, ctx.out / f"noise_{scenario}.png")
        write_csv(sweep, ctx.out / f"noise_{scenario}.csv")
        ctx.figures.append((f"{label} ({scenario}): normalised reward under deployment noise", f"noise_{scenario}.png"))
        ctx.notes.append(
            f"{scenario}: 1 = {sweep.reference} (r_ref {sweep.r_ref:.3f}), 0 = uniform-random team (r_random {sweep.r_random:.3f}); "
            f"policy actions {sweep.actions}, {ctx.scale.episodes} episodes per run and level."
        )
        if not sweep.normalisable:
            ctx.notes.append(f"{scenario}: the reference does not beat the random team, so the normalised reward is undefined (NaN).")

        def at(m, key, levels_=high, rows=sweep.rows):
            return _mean([r[key] for r in rows if r["model"] == m and r["noise"] in levels_])

        clean = {m: at(m, "normalised_mean", [0.0]) for m in MODELS}
        noisy = {m: at(m, "normalised_mean") for m in MODELS}
        success = {m: at(m, "success") for m in MODELS} if sweep.rows[0]["success"] is not None else None
        for m in MODELS:
            ctx.notes.append(
                f"{scenario} {m}: normalised reward {_f(clean[m])} at noise 0, {_f(noisy[m])} averaged over noise >= 1"
                + (f"; success {_f(success[m])} over noise >= 1" if success else "")
            )
        ctx.claim(
            f"{label}: HetGPPO degrades less than GPPO under noise",
            "both 1 at noise 0; homogeneous teams lose the task quickly or degrade rapidly",
            f"normalised reward at noise 0: gppo {_f(clean['gppo'])}, hetgppo {_f(clean['hetgppo'])}; "
            f"over noise >= 1: gppo {_f(noisy['gppo'])}, hetgppo {_f(noisy['hetgppo'])}",
            V.verdict_degrades_less(clean["gppo"], clean["hetgppo"], noisy["gppo"], noisy["hetgppo"]),
        )
        if success is not None:
            ctx.claim(
                f"{scenario}: HetGPPO still completes the task ~20 % of the time at high noise",
                "~20 %",
                f"hetgppo success {_f(success['hetgppo'])}, gppo {_f(success['gppo'])} (noise >= 1)",
                V.verdict_high_noise_success(clean["gppo"], clean["hetgppo"], success["gppo"], success["hetgppo"]),
            )


# ----------------------------------------------------------------------------- Fig. 6
ROT_KEYS = ("rollout/crossing_rot", "rollout/rot_rew")


def fig6_passage_size(ctx: Context) -> None:
    (scenario,) = FIGURE_SCENARIOS[ctx.name]
    runs = ctx.train(scenario, MODELS)
    curves = training_curves(runs, metric="success")
    plot_training(curves, ctx.out / "passage_size_success.png", "success", "iterations", scenario)
    ctx.figures.append((f"Training success rate on {scenario}", "passage_size_success.png"))
    groups = runs_by_model(runs)
    final = {m: _mean([final_success(d) for d in ds]) for m, ds in groups.items()}
    best = {m: float(max(c.mean)) for m, c in curves.items()}
    rot = {(m, k): _mean([final_mean(d, k) for d in ds]) for m, ds in groups.items() for k in ROT_KEYS}
    rot_text = lambda m: f"crossing_rot {_f(rot[m, ROT_KEYS[0]])}, rot_rew {_f(rot[m, ROT_KEYS[1]])}"  # noqa: E731
    ctx.claim(
        "HetGPPO learns to cross the passage",
        "HetGPPO succeeds",
        f"hetgppo success over the last 5 iterations {final['hetgppo']:.2f} (best iteration {best['hetgppo']:.2f})",
        V.verdict_hetgppo_crosses(final["hetgppo"]),
    )
    ctx.claim(
        "HetGPPO crosses with each robot through its own gap (rod parallel to the wall)",
        "bigger robot through the bigger gap, smaller through the smaller",
        f"rod angle, last 5 iterations: hetgppo {rot_text('hetgppo')}; gppo {rot_text('gppo')}",
        V.verdict_crosses_horizontally(final["hetgppo"], rot["hetgppo", ROT_KEYS[0]]),
    )
    ctx.claim(
        "GPPO never crosses",
        "GPPO success 0",
        f"gppo success over the last 5 iterations {final['gppo']:.2f} (best iteration {best['gppo']:.2f})",
        V.verdict_gppo_never_crosses(final["hetgppo"], best["gppo"]),
    )
    ctx.notes.append(
        "Success is VMAS's `passed` signal (both robots across the wall), per environment. The rod is not collidable, "
        "so a vertical rod can pass the big gap one robot after the other: the rod's angle tells the crossings apart. "
        "`rollout/crossing_rot` is its angle at the crossing (+1 horizontal, the heterogeneous crossing; 0 vertical); "
        "`rollout/rot_rew` is the episode's sum of VMAS's rotation reward, cos(rod angle − passage angle) at the "
        "episode's end minus at its start, which a vertical crossing can still turn to +1 afterwards, so only "
        "crossing_rot judges the claim (inconclusive where metrics.csv lacks it)."
    )


# ----------------------------------------------------------------------------- Fig. 7
def fig7_training_noise(ctx: Context) -> None:
    (scenario,) = FIGURE_SCENARIOS[ctx.name]
    runs = ctx.train(scenario, MODELS, {"env.obs_noise": ctx.scale.training_noise})
    rows = success_by_noise(runs)
    plot_success_by_noise(rows, ctx.out / "training_noise.png")
    ctx.figures.append((f"Success after training against training observation noise ({scenario})", "training_noise.png"))
    at = {(r["model"], r["obs_noise"]): r["success_mean"] for r in rows}
    s = V.TRAINING_NOISE
    g0, h0, gs, hs = at.get(("gppo", 0.0)), at.get(("hetgppo", 0.0)), at.get(("gppo", s)), at.get(("hetgppo", s))
    ctx.claim(
        "Both models solve the task without noise",
        "both optimal at noise 0",
        f"gppo {_f(g0)}, hetgppo {_f(h0)}",
        V.verdict_both_solve_noise_free(g0, h0),
    )
    ctx.claim(
        f"At training noise {s:g} HetGPPO keeps > 80 % success, GPPO < 40 %",
        "HetGPPO > 0.8, GPPO < 0.4",
        f"hetgppo {_f(hs)}, gppo {_f(gs)}",
        V.verdict_training_noise(g0, h0, gs, hs),
    )


# ----------------------------------------------------------------------------- Fig. 8
def fig8_deployment(ctx: Context) -> None:
    (scenario,) = FIGURE_SCENARIOS[ctx.name]
    runs = runs_by_model(ctx.train(scenario, MODELS))
    n, seconds = ctx.scale.deploy_runs, ctx.scale.deploy_seconds
    deployments = [deploy(runs[m][0], c, runs=n, seconds=seconds, checkpoint="best") for c in (IDEAL, REAL_LIKE) for m in MODELS]
    plot_deployments(deployments, ctx.out / "deployment.png", seconds)
    ctx.figures.append(("Task completion over time, ideal vs real-like (delay 2 steps, velocity noise ±0.15)", "deployment.png"))
    done = {(d.model, d.conditions.name): d.completed_within(60.0) for d in deployments}
    fast = {(d.model, d.conditions.name): d.completed_within(15.0) for d in deployments}
    ctx.claim(
        "In simulation both models complete every run within 15 s",
        "10/10 within 15 s for both",
        f"gppo {fast['gppo', 'ideal']}/{n}, hetgppo {fast['hetgppo', 'ideal']}/{n} within 15 s "
        f"({done['gppo', 'ideal']}/{n} and {done['hetgppo', 'ideal']}/{n} within 60 s)",
        V.verdict_ideal_within(fast["gppo", "ideal"], fast["hetgppo", "ideal"], n),
    )
    ctx.claim(
        "Under real-world conditions GPPO fails often, HetGPPO does not",
        "GPPO 5/10 within 60 s, HetGPPO 10/10 (real robots)",
        f"real-like: gppo {done['gppo', 'real-like']}/{n}, hetgppo {done['hetgppo', 'real-like']}/{n} within 60 s",
        V.verdict_real_like(done["gppo", "ideal"], done["hetgppo", "ideal"], done["gppo", "real-like"], done["hetgppo", "real-like"], n),
    )
    ctx.notes.append(
        f"Each of the {n} runs per model and condition is its own seeded reset (give_way draws its spawn noise once per "
        "reset), played with mean actions from the best checkpoint."
    )


FIGURES = {
    "fig3-vector-field": (fig3_vector_field, "Fig. 3: vector fields of GPPO and HetGPPO on Scenario A"),
    "fig4-give-way": (fig4_give_way, "Fig. 4b: training on Scenario B"),
    "fig5-noise": (fig5_noise, "Fig. 5: resilience to deployment noise"),
    "fig6-passage-size": (fig6_passage_size, "Fig. 6: passage with differently sized robots"),
    "fig7-training-noise": (fig7_training_noise, "Fig. 7: resilience to training noise (asymmetric package)"),
    "fig8-deployment": (fig8_deployment, "Fig. 8: real-world-like deployment of give_way"),
}
