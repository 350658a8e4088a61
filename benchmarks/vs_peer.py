"""hetmarl against BenchMARL, side by side: learning per frame and per second on one scenario.

    python benchmarks/vs_peer.py SCENARIO [--model hetgppo|gppo] [--seeds 0 1 2] [--iterations N]
                                 [--preset paper|fast] [--set KEY=VALUE ...] [--out DIR]

For each seed it trains hetmarl's model and BenchMARL's IPPO with its GNN model at the same
time, one thread each, on the same VMAS scenario and kwargs, with the same episode length,
frames per iteration and PPO settings (those of hetmarl's resolved config: the preset, the
scenario's defaults and ``--set``). ``hetgppo`` is compared with BenchMARL without parameter
sharing (``share_policy_params=False``, ``share_param_critic=False``: BenchMARL's own form of
HetGPPO), ``gppo`` with BenchMARL with sharing.

What each side keeps of its own is what is being compared: hetmarl its model (encoder, GNN with
edge features, decoders), its TanhNormal with a clamped log-std, its KL penalty, advantage
standardisation and value normalisation; BenchMARL its TanhNormal with a biased-softplus scale,
no advantage standardisation, and a GraphConv GNN whose node features are the whole observation.
Both train a critic that is a network of its own, clipped apart from the policy.

It prints, per frame budget, the mean return per agent (and success where the scenario has one)
of both, averaged over the seeds; the wall time per iteration of both; hetmarl's wall time to the
peer's final return; it writes ``summary.md``, ``curves.csv`` (with each side's policy entropy
per iteration, that of the Gaussian before the tanh), ``curves.png`` and ``settings.json`` to ``--out``.

The peer lives in its own virtual environment, ``.peer/`` in the repository, built on first use
with the pinned versions below; it is never one of hetmarl's dependencies.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from curves import Curve, median, nanmean, plot_curves, read_hetmarl, read_peer, time_to
from hetmarl.envs.registry import spec_for
from hetmarl.errors import HetmarlError
from hetmarl.machine import describe, product_rates
from hetmarl.paper.peer import SETTINGS, settings_of
from hetmarl.presets import resolve_config
from hetmarl.rundir import read_config
from hetmarl.training.sizing import num_envs_for

ROOT = Path(__file__).resolve().parent.parent
PEER_VENV = ROOT / ".peer"
PEER_PACKAGES = ["benchmarl==1.5.2", "torchrl==0.11.1", "tensordict==0.11.0", "torch_geometric==2.8.1", "vmas==1.5.2"]
PEER_TORCH = "torch==2.13.0"  # the CPU wheel hetmarl uses, so both sides run the same kernels
EVAL_EPISODES = 200
"""Episodes each side's final policy is evaluated on (mean actions, no observation noise), spread
over the scenario's ``eval_rounds`` seeded resets as ``hetmarl eval`` spreads them."""


def peer_python() -> Path:
    """The peer venv's interpreter, building the venv first if it is missing."""
    python = PEER_VENV / "bin" / "python"
    stamp = PEER_VENV / "installed.txt"
    wanted = "\n".join([PEER_TORCH, *PEER_PACKAGES])
    if stamp.exists() and stamp.read_text() == wanted:
        return python
    print(f"building the peer's virtual environment in {PEER_VENV.relative_to(ROOT)} ...", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(PEER_VENV)], check=True)
    pip = [str(python), "-m", "pip", "install", "--quiet"]
    subprocess.run([*pip, PEER_TORCH], check=True)
    constraint = PEER_VENV / "constraints.txt"
    constraint.write_text(PEER_TORCH + "\n")  # the peer's packages must not replace torch
    subprocess.run([*pip, "-c", str(constraint), *PEER_PACKAGES], check=True)
    stamp.write_text(wanted)
    return python


def peer_spec(cfg, seed: int, share: bool) -> dict:
    spec = spec_for(cfg.env.scenario)
    kwargs = dict(cfg.env.kwargs)
    if cfg.env.obs_noise:
        kwargs["obs_noise"] = cfg.env.obs_noise  # VMAS's own U(-sigma, sigma) noise; hetmarl adds the same itself
    return {
        "scenario": cfg.env.scenario,
        "factory": spec.factory,
        "success": spec.success,
        "kwargs": kwargs,
        "max_steps": cfg.env.episode_steps,
        "n_envs": num_envs_for(cfg),
        "share": share,
        "gamma": cfg.ppo.gamma,
        "lr": cfg.ppo.lr,
        "max_grad_norm": cfg.ppo.max_grad_norm,
        "iterations": cfg.train.iterations,
        "epochs": cfg.ppo.epochs,
        "minibatch_size": cfg.ppo.minibatch_size,
        "clip": cfg.ppo.clip,
        "gae_lambda": cfg.ppo.gae_lambda,
        "entropy_coeff": cfg.ppo.entropy_coeff,
        "activation": cfg.model.activation,
        "hidden": cfg.model.hidden,
        "seed": seed,
        "threads": 1,
        "src": str(ROOT / "src"),
        "eval_rounds": spec.eval_rounds,
        "eval_envs": EVAL_EPISODES // spec.eval_rounds,
    }


def run_pair(args, seed: int, out: Path) -> tuple[Curve, Curve]:
    """Both trainings of one seed, started together, one thread each."""
    run_dir, peer_csv = out / f"hetmarl-s{seed}", out / f"peer-s{seed}.csv"
    overrides = [*args.set, f"train.seed={seed}", "train.update_threads=1", "train.threads=1", "train.device=cpu"]
    resolved = [*overrides, f"model.name={args.model}", f"train.iterations={args.iterations}"]
    cfg = resolve_config(args.scenario, args.preset, overrides=resolved)
    (out / SETTINGS).write_text(json.dumps(settings_of(cfg), indent=1))  # what a report compares with its runs
    spec_path = out / f"peer-s{seed}.json"
    spec_path.write_text(json.dumps(peer_spec(cfg, seed, share=args.model != "hetgppo"), indent=1))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    hetmarl_cmd = [sys.executable, "-m", "hetmarl", "train", args.scenario, "--model", args.model, "--preset", args.preset]
    hetmarl_cmd += ["--iterations", str(args.iterations), "--out", str(run_dir), "--overwrite", "--no-progress"]
    for o in overrides:
        hetmarl_cmd += ["--set", o]
    peer_cmd = [str(peer_python()), str(ROOT / "benchmarks" / "peer_benchmarl.py"), str(spec_path), str(peer_csv)]
    with (out / f"hetmarl-s{seed}.log").open("w") as hlog, (out / f"peer-s{seed}.log").open("w") as plog:
        procs = [subprocess.Popen(hetmarl_cmd, env=env, stdout=hlog, stderr=subprocess.STDOUT)]
        procs.append(subprocess.Popen(peer_cmd, env=env, stdout=plog, stderr=subprocess.STDOUT))
        try:
            codes = [p.wait() for p in procs]
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
    if codes[0]:
        raise SystemExit(f"seed {seed}: hetmarl's training failed (exit code {codes[0]}); see {out}/hetmarl-s{seed}.log")
    if codes[1]:  # the summary says where the peer's curve ends and why
        print(f"seed {seed}: the peer's training failed (exit code {codes[1]}); see {out}/peer-s{seed}.log", file=sys.stderr)
    evaluate_run(run_dir, out / f"hetmarl-s{seed}.eval.json", env)
    return read_hetmarl(run_dir), read_peer(peer_csv)


def stopped_early(out: Path, side: str, seed: int, curve: Curve, iterations: int) -> str | None:
    """A line for a side whose curve ends before ``iterations``, with the last error of its log."""
    if len(curve.reward) >= iterations:
        return None
    log = out / f"{side}-s{seed}.log"
    text = [line.strip() for line in (log.read_text(errors="replace").splitlines() if log.exists() else [])]
    errors = [i for i, line in enumerate(text) if "Error" in line]
    why = ""
    if errors:  # the exception's line; a bare name (an assert) with the source line above it
        last = errors[-1]
        why = f": {text[last]}" + (f" at `{text[last - 1]}`" if ":" not in text[last] and last > 0 else "")
    return f"- seed {seed}: {side}'s training stopped after iteration {len(curve.reward)} of {iterations} ({log.name}{why})"


def evaluate_run(run_dir: Path, path: Path, env: dict[str, str]) -> None:
    """``hetmarl eval RUN --json`` (mean actions, no noise, EVAL_EPISODES episodes) written to ``path``."""
    evaluation = subprocess.run(
        [sys.executable, "-m", "hetmarl", "eval", str(run_dir), "--episodes", str(EVAL_EPISODES), "--json"],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    path.write_text(evaluation.stdout.strip().splitlines()[-1])


def final_evaluations(out: Path, seeds: list[int]) -> list[str]:
    """Lines comparing both sides' final policies (mean actions, no observation noise), where
    both evaluations are on disk."""
    pairs, alone = [], []
    for s in seeds:
        paths = (out / f"hetmarl-s{s}.eval.json", out / f"peer-s{s}.eval.json")
        if all(p.exists() for p in paths):
            pairs.append((s, *(json.loads(p.read_text()) for p in paths)))
        elif paths[0].exists():  # the peer has no final policy (its training stopped)
            alone.append((s, json.loads(paths[0].read_text())))
    if not pairs and not alone:
        return []
    lines = ["", f"Final policies, mean actions, no observation noise, {EVAL_EPISODES} episodes each:"]
    for s, h in alone:
        success = "" if h["success"] is None else f", success {h['success']:.2f}"
        lines.append(f"- seed {s}: return hetmarl {h['reward_mean']:.3f}{success}; the peer has no final policy")
    if not pairs:
        return lines
    for s, h, p in pairs:
        success = "" if h["success"] is None else f"; success hetmarl {h['success']:.2f}, peer {p['success']:.2f}"
        lines.append(f"- seed {s}: return hetmarl {h['reward_mean']:.3f}, peer {p['reward_mean']:.3f}{success}")
    ours, theirs = nanmean([h["reward_mean"] for _, h, _ in pairs]), nanmean([p["reward_mean"] for _, _, p in pairs])
    lines.append(f"- mean over seeds: return hetmarl {ours:.3f}, peer {theirs:.3f}")
    return lines


def trained_as(run_dir: Path) -> str:
    """hetmarl's model and update precision, from the run's own config.yaml."""
    try:
        cfg = read_config(run_dir / "config.yaml")
    except HetmarlError as err:
        return f"its config.yaml is unreadable ({err})"
    return f"width {cfg.model.hidden}, {cfg.model.activation}; update in {cfg.train.precision}"


def summarise(args, pairs: dict[int, tuple[Curve, Curve]], out: Path) -> str:
    seeds = sorted(pairs)
    n = min(min(len(h.reward), len(p.reward)) for h, p in pairs.values())
    step = max(1, n // 10)
    gauge = product_rates(4096, 48, threads=1)
    sharing = "with" if args.model != "hetgppo" else "without"
    has_success = not all(math.isnan(s) for h, _ in pairs.values() for s in h.success)
    lines = [
        f"# hetmarl `{args.model}` against BenchMARL IPPO + GNN ({sharing} sharing) on {args.scenario}",
        "",
        f"Command: `python benchmarks/vs_peer.py {' '.join(a for a in sys.argv[1:] if a != '--summary-only')}`",
        f"Peer: {', '.join(PEER_PACKAGES)}, {PEER_TORCH}. Both sides one thread, run at the same time.",
        f"hetmarl: {trained_as(out / f'hetmarl-s{seeds[0]}')}.",
        f"Machine: {describe()}; [4096, 48] products on one thread as this summary was written: "
        f"float32 {gauge[0]:.0f} GFLOP/s, bf16 {gauge[1]:.0f} GFLOP/s.",
        f"Seeds {seeds}; each row: the mean over seeds and over its iterations of the batch's mean return per agent.",
        "",
        "| iterations | frames at the end | hetmarl return | peer return |" + (" hetmarl success | peer success |" if has_success else ""),
        "|---|---|---|---|" + ("---|---|" if has_success else ""),
    ]

    def binned(side: int, field: str, window: range) -> float:
        return nanmean([getattr(pairs[s][side], field)[i] for s in seeds for i in window])

    rows = []
    for end in range(step, n + 1, step):  # bins of ``step`` iterations: one iteration's batch is noisy
        window = range(end - step, end)
        frames = pairs[seeds[0]][0].frames[end - 1]
        row = f"| {end - step + 1}-{end} | {frames:,} | {binned(0, 'reward', window):.3f} | {binned(1, 'reward', window):.3f} |"
        if has_success:
            row += f" {binned(0, 'success', window):.2f} | {binned(1, 'success', window):.2f} |"
        rows.append(row)
    lines += rows
    h_wall = median([w for h, _ in pairs.values() for w in h.wall_s[1:n]])
    p_wall = median([w for _, p in pairs.values() for w in p.wall_s[1:n]])
    lines += [
        "",
        f"Wall time per iteration (median, first iteration left out): hetmarl {h_wall:.2f} s, peer {p_wall:.2f} s, "
        f"ratio {h_wall / p_wall:.2f}.",
    ]
    ratios = []
    for s in seeds:
        h, p = pairs[s]
        target = nanmean(p.reward[max(0, n - 3) : n])
        th, tp = time_to(h, target), time_to(p, target)
        ratios.append(th / tp if tp > 0 else math.nan)
        lines.append(f"- seed {s}: peer's final return {target:.3f}; reached by hetmarl at {th:.0f} s, by the peer at {tp:.0f} s")
    lines.append(f"Wall-time ratio to the peer's final return (median over seeds; NaN: hetmarl never reached it): {median(ratios):.2f}")
    early = [stopped_early(out, side, s, pairs[s][i], args.iterations) for s in seeds for i, side in enumerate(("hetmarl", "peer"))]
    if any(early):
        lines += ["", "Trainings that stopped before the last iteration (the rows above end where both sides have data):"]
        lines += [line for line in early if line]
    lines += final_evaluations(out, seeds)
    text = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(text)
    with (out / "curves.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["side", "seed", "iteration", "frames", "reward_mean", "success", "entropy", "elapsed_s"])
        for s in seeds:
            for side, c in zip(("hetmarl", "peer"), pairs[s]):
                for i in range(len(c.reward)):
                    w.writerow([side, s, i + 1, c.frames[i], c.reward[i], c.success[i], c.entropy[i], f"{c.elapsed[i]:.2f}"])
    plot(args, pairs, out)
    return text


def plot(args, pairs: dict[int, tuple[Curve, Curve]], out: Path) -> None:
    first = min(pairs)
    lines = []
    for s, (h, p) in sorted(pairs.items()):
        lines += [("hetmarl" if s == first else None, "C0", h), ("BenchMARL" if s == first else None, "C1", p)]
    plot_curves(
        lines,
        "wall time (min, one thread each)",
        "mean return per agent",
        f"{args.scenario}: hetmarl {args.model} vs BenchMARL IPPO+GNN",
        out / "curves.png",
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--model", default="hetgppo", choices=("hetgppo", "gppo"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--iterations", type=int, default=50)
    parser.add_argument("--preset", default="paper", choices=("paper", "fast"))
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="hetmarl config key (shared ones reach the peer)")
    parser.add_argument("--out", type=Path, default=None, help="default: runs/vs_peer/SCENARIO-MODEL-TIME")
    parser.add_argument("--pairs", type=int, default=1, help="seeds trained at once (each pair takes two cores)")
    parser.add_argument("--summary-only", action="store_true", help="summarise the runs already in --out")
    args = parser.parse_args()
    out = args.out or ROOT / "runs" / "vs_peer" / f"{args.scenario}-{args.model}-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    pairs: dict[int, tuple[Curve, Curve]] = {}
    if args.summary_only:
        for s in args.seeds:
            pairs[s] = (read_hetmarl(out / f"hetmarl-s{s}"), read_peer(out / f"peer-s{s}.csv"))
    else:
        peer_python()
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(args.pairs) as pool:
            futures = {s: pool.submit(run_pair, args, s, out) for s in args.seeds}
            pairs = {s: f.result() for s, f in futures.items()}
    print(summarise(args, pairs, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
