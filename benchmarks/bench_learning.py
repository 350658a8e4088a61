"""Wall-clock to solve: HetGPPO with the `fast` preset on give_way and het_mass.

    python benchmarks/bench_learning.py [--seeds 0 1 2] [--models hetgppo gppo] [--scenarios give_way het_mass]

give_way: training wall time until the batch success rate first reaches 0.9.
het_mass: training wall time until the deterministic policy's return reaches 90 % of the
"only the light agent pushes" scripted return, both measured on the same 10 x 50 evaluation
episodes (het_mass resamples the masses per reset, shared by the batch, so several resets).
Wall time counts collection and updates only (not the evaluations this script adds).
Prints one line per run and the median over seeds.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile

import torch

from hetmarl.curriculum import Callback
from hetmarl.envs import TeamEnv
from hetmarl.machine import describe
from hetmarl.presets import resolve_config
from hetmarl.training import train

EVAL_ROUNDS, EVAL_ENVS = 10, 50


class StopWhenSolved(Callback):
    """Records the training wall time at which ``solved(trainer, metrics)`` first holds, then stops."""

    def __init__(self, solved):
        self.solved = solved
        self.at: tuple[int, float] | None = None

    def on_iteration_end(self, trainer, iteration, metrics):
        if self.at is None and self.solved(trainer, metrics):
            self.at = (iteration + 1, trainer.elapsed)
            trainer.cfg.train.iterations = iteration + 1  # stop after this iteration


def het_mass_return(env: TeamEnv, policy) -> float:
    """Mean per-agent return over EVAL_ROUNDS seeded resets of EVAL_ENVS envs."""
    total = 0.0
    with torch.no_grad():
        for r in range(EVAL_ROUNDS):
            env.seed(10_000 + r)
            obs = env.reset()
            ret = torch.zeros(env.num_envs, env.n_agents)
            for _ in range(200):
                obs, reward, *_ = env.step(policy(obs))
                ret += reward
            total += ret.mean().item()
    return total / EVAL_ROUNDS


def light_agent_only(obs):
    action = torch.zeros(obs.shape[0], 2, 2)
    action[:, 1, 0] = 1.0  # agent 1 is the light one
    return action


def run(
    scenario: str, model: str, seed: int, max_iterations: int, update_threads: int | None, extra: list[str]
) -> tuple[int, float] | None:
    overrides = [f"model.name={model}", f"train.seed={seed}", f"train.iterations={max_iterations}", *extra]
    if update_threads:
        overrides.append(f"train.update_threads={update_threads}")
    cfg = resolve_config(scenario, "fast", overrides=overrides)
    if scenario == "give_way":
        stop = StopWhenSolved(lambda t, m: m["rollout/success"] >= 0.9)
    else:
        eval_env = TeamEnv(cfg.env, EVAL_ENVS)
        target = 0.9 * het_mass_return(eval_env, light_agent_only)
        print(f"  het_mass light-agent-only return {target / 0.9:.2f}; target {target:.2f}")
        stop = StopWhenSolved(lambda t, m: het_mass_return(eval_env, lambda o: t.model(o)[0]) >= target)
    with tempfile.TemporaryDirectory() as tmp:
        train(cfg, out=f"{tmp}/run", callbacks=[stop], tensorboard=False)
    return stop.at


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--models", nargs="+", default=["hetgppo"])
    ap.add_argument("--scenarios", nargs="+", default=["give_way", "het_mass"])
    ap.add_argument("--max-iterations", type=int, default=150)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config overrides (e.g. to compare presets)")
    ap.add_argument("--update-threads", type=int, default=None, help="default: every usable core; give 1 when running two at once")
    args = ap.parse_args()
    print(f"machine: {describe()}")
    torch.set_num_threads(1)
    for scenario in args.scenarios:
        for model in args.models:
            times = []
            for seed in args.seeds:
                at = run(scenario, model, seed, args.max_iterations, args.update_threads, args.set)
                if at is None:
                    print(f"{scenario:9s} {model:8s} seed {seed}: not solved in {args.max_iterations} iterations", flush=True)
                else:
                    print(f"{scenario:9s} {model:8s} seed {seed}: solved at iteration {at[0]}, {at[1]:.0f} s", flush=True)
                    times.append(at[1])
            solved = f"median {statistics.median(times):.0f} s over {len(times)} solved" if times else "none solved"
            print(f"{scenario:9s} {model:8s} {solved} of {len(args.seeds)} seeds")


if __name__ == "__main__":
    main()
