"""The learning of several commits, side by side: train and evaluate each commit's own code.

    python benchmarks/bisect_learning.py COMMIT [COMMIT ...] [--scenario het_mass] [--model gppo]
        [--seeds 0 1 2] [--iterations 40] [--episodes 50] [--set KEY=VALUE ...] [--parallel 2]

Each commit is checked out in a temporary git worktree and run from its source with this
interpreter (``PYTHONPATH=WORKTREE/src``): ``hetmarl train`` with one update thread, then
``hetmarl eval --episodes N --json`` of the last checkpoint, by that commit's own code. It prints
the evaluated mean return per agent of every seed and their mean, one line per commit, so a
change in learning between two commits can be bisected over several seeds. ``WORKTREE``\\ s are
removed at the end; the runs stay in ``--out``. ``HEAD`` and ``WORKTREE`` (the working tree as it
is, uncommitted changes included) are accepted as commits.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def checkout(commit: str, scratch: Path) -> tuple[str, Path]:
    """(short sha, source tree) of ``commit``; ``WORKTREE`` is this checkout as it stands."""
    if commit == "WORKTREE":
        return "worktree", ROOT
    sha = subprocess.run(["git", "rev-parse", "--short", commit], cwd=ROOT, check=True, capture_output=True, text=True).stdout.strip()
    tree = scratch / sha
    if not tree.exists():
        subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(tree), sha], cwd=ROOT, check=True)
    return sha, tree


def train_and_eval(tree: Path, sha: str, seed: int, args, out: Path) -> float:
    run = out / f"{sha}-s{seed}"
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "hetmarl", "train", args.scenario, "--model", args.model, "--seed", str(seed)]
    cmd += ["--iterations", str(args.iterations), "--out", str(run), "--overwrite", "--no-progress", "--set", "train.update_threads=1"]
    for o in args.set:
        cmd += ["--set", o]
    if not (run / "metrics.csv").exists() or sum(1 for _ in (run / "metrics.csv").open()) <= args.iterations:
        subprocess.run(cmd, env=env, check=True, capture_output=True, cwd=tree)
    result = subprocess.run(
        [sys.executable, "-m", "hetmarl", "eval", str(run), "--episodes", str(args.episodes), "--json"],
        env=env,
        check=True,
        capture_output=True,
        text=True,
        cwd=tree,
    )
    return float(json.loads(result.stdout.strip().splitlines()[-1])["reward_mean"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("commits", nargs="+")
    parser.add_argument("--scenario", default="het_mass")
    parser.add_argument("--model", default="gppo")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--parallel", type=int, default=2, help="trainings at once, one thread each")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bisect")
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so that the worktrees are removed
    args.out = args.out.resolve()  # the trainings run inside their worktrees
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="hetmarl-bisect-") as tmp:
        scratch = Path(tmp)
        trees = [checkout(c, scratch) for c in args.commits]
        try:
            started = time.perf_counter()
            with ThreadPoolExecutor(args.parallel) as pool:
                jobs = {(sha, s): pool.submit(train_and_eval, tree, sha, s, args, args.out) for sha, tree in trees for s in args.seeds}
                returns = {key: job.result() for key, job in jobs.items()}
            print(f"{args.scenario} {args.model}, {args.iterations} iterations, eval {args.episodes} episodes, set {args.set or 'none'}")
            for commit, (sha, _) in zip(args.commits, trees):
                per_seed = [returns[(sha, s)] for s in args.seeds]
                seeds = "  ".join(f"s{s} {r:7.2f}" for s, r in zip(args.seeds, per_seed))
                print(f"{commit:>12} ({sha}): {seeds}   mean {statistics.mean(per_seed):7.2f}")
            print(f"({time.perf_counter() - started:.0f} s)")
        finally:
            for _, tree in trees:
                if tree != ROOT:
                    subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
