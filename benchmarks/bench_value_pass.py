"""What the rollout's one batched value pass saves against valuing every step.

    python benchmarks/bench_value_pass.py [--repeats 3] [--cases give_way:hetgppo het_mass:gppo]

A critic of its own (``model.critic=separate``, mappo) reads nothing of the policy's pass, so
``collect`` values the rollout's observations in one batched pass after it (``ActorCritic.act``
returns no value). This prints, per case at its fast-preset batch and one thread, the median
collection time of that against the same model valued at every step (a wrapper with only
``forward``, the path any other module takes), alternating, the ratio, and the largest
difference between the two rollouts' values.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hetmarl.envs import TeamEnv
from hetmarl.machine import describe
from hetmarl.models import build_model
from hetmarl.ppo import collect
from hetmarl.presets import resolve_config
from hetmarl.training.sizing import num_envs_for


class EveryStep(torch.nn.Module):
    """The model without ``act``: the rollout takes all three outputs of ``forward`` per step."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, obs: torch.Tensor):
        return self.model(obs)

    def executed(self, action: torch.Tensor) -> torch.Tensor:
        return self.model.executed(action)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cases", nargs="+", default=["give_way:hetgppo", "het_mass:gppo", "het_mass:hetgppo"], help="SCENARIO:MODEL")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {describe()}")
    for case in args.cases:
        scenario, model_name = case.split(":")
        cfg = resolve_config(scenario, "fast", overrides=[f"model.name={model_name}"])
        env = TeamEnv(cfg.env, num_envs_for(cfg), torch.device("cpu"), seed=0)
        model = build_model(cfg.model, env).eval()
        times: dict[str, list[float]] = {"every step": [], "one pass": []}
        gap = 0.0
        for r in range(args.repeats):
            values = {}
            for name, m in (("every step", EveryStep(model)), ("one pass", model)):
                env.seed(r)
                start = time.perf_counter()
                rollout, _ = collect(env, m, cfg.env.episode_steps, torch.Generator().manual_seed(r))
                times[name].append(time.perf_counter() - start)
                values[name] = rollout.values
            gap = max(gap, float((values["one pass"] - values["every step"]).abs().max()))
        every, once = statistics.median(times["every step"]), statistics.median(times["one pass"])
        print(
            f"{scenario} {model_name} ({cfg.model.critic} critic, {num_envs_for(cfg)} envs x {cfg.env.episode_steps} steps): "
            f"collection valued every step {every:.2f} s, in one pass {once:.2f} s, ratio {once / every:.2f}; "
            f"largest value difference {gap:.1e}"
        )


if __name__ == "__main__":
    main()
