"""How far the update's bf16 forward pass moves the PPO ratio before any gradient step.

    python benchmarks/precision_ratio.py RUN_DIR [--checkpoint last] [--envs 60]

``train.precision=bf16`` runs the update's forward pass under autocast, while the rollout that
recorded the actions' log-probabilities ran in float32. So even with the weights unchanged the
ratio of the first minibatch is not exactly 1. This collects one batch with the checkpoint's
policy (sampled actions, as training does), then evaluates the policy on it in float32 and in
bf16 and prints, for each, the mean |ratio - 1|, the fraction of samples outside the clip range
and the mean KL to the recorded Gaussians: the noise floor that bf16 adds to what the clip and
the KL penalty see. float32 gives 0 up to rounding.
"""

from __future__ import annotations

import argparse

import torch

from hetmarl.envs import TeamEnv
from hetmarl.evaluate import EVAL_SEED, load_run, policy_for
from hetmarl.machine import describe
from hetmarl.ppo import collect
from hetmarl.ppo import distributions as D

SAMPLES = 20_000


@torch.no_grad()
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--checkpoint", default="last")
    parser.add_argument("--envs", type=int, default=60)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(describe())
    cfg, state, path = load_run(args.run_dir, args.checkpoint)
    env = TeamEnv(cfg.env, num_envs=args.envs, seed=EVAL_SEED)
    model = policy_for(cfg, state, env)
    rollout, _ = collect(env, model, cfg.env.episode_steps, torch.Generator().manual_seed(EVAL_SEED))
    obs, actions, log_probs, means, log_stds = (
        x.flatten(0, 1)[:SAMPLES] for x in (rollout.obs, rollout.actions, rollout.log_probs, rollout.means, rollout.log_stds)
    )
    std = float(log_stds.exp().mean())
    print(f"{args.run_dir} {path.name}: {len(obs)} samples, mean policy std {std:.3f}, clip {cfg.ppo.clip}, KL target {cfg.ppo.kl_target}")
    for name, bf16 in (("float32", False), ("bf16", True)):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            mean, log_std, _ = model(obs)
        mean, log_std = mean.float(), log_std.float()
        deviation = (torch.exp(D.log_prob(actions, mean, log_std) - log_probs) - 1).abs()
        kl = D.kl_divergence(means, log_stds, mean, log_std).mean()
        outside = float((deviation > cfg.ppo.clip).float().mean())
        print(f"{name:8s}: mean |ratio - 1| {float(deviation.mean()):.4f}, outside the clip {outside:.4f}, KL {float(kl):.6f}")


if __name__ == "__main__":
    main()
