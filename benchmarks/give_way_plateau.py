"""Which change lets a give_way team stuck on the 6.2 plateau leave it? A controlled test.

    python benchmarks/give_way_plateau.py RUN_DIR [--checkpoint last] [--iterations 12]
                                         [--variants baseline entropy recess_penalty epochs no_clip]

Every variant continues training from the *same* checkpoint of a stuck run (same weights,
optimizer state, KL coefficient and iteration seeds) with one setting changed, and prints the
positional reward (8.6 = both robots home; 6.2 = one home, one parked in the recess) and the
success rate of each continued iteration. The variants are the causes the settings notes name:

- ``baseline``: nothing changed (the control);
- ``entropy``: an entropy bonus of 0.01 (the authors' current script) against exploration
  noise shrinking below the controller's dead zone;
- ``recess_penalty``: contacts with the recess walls cost -0.1 now (the curriculum switches
  this on only once the positional reward exceeds 8, which a stuck team never reaches);
- ``epochs``: three times the gradient steps per iteration (24 epochs instead of 8);
- ``no_clip``: no gradient-norm clipping (RLlib's default in the authors' runs);
- ``lr``: a learning rate three times lower (3e-4 instead of 1e-3);
- ``mean_penalty``: a penalty of 0.01 on the squared pre-squash action mean, against a mean
  saturated at the tanh bound (no gradient, clamped exploration).
"""

from __future__ import annotations

import argparse
import copy

import torch

from hetmarl.evaluate import load_run
from hetmarl.machine import describe
from hetmarl.training import Trainer

VARIANTS = {
    "baseline": {},
    "entropy": {"ppo.entropy_coeff": 0.01},
    "recess_penalty": {"env.kwargs.passage_collision_penalty": -0.1},
    "epochs": {"ppo.epochs": 24},
    "no_clip": {"ppo.max_grad_norm": None},
    "lr": {"ppo.lr": 3e-4},
    "mean_penalty": {"ppo.mean_penalty": 0.01},
}


def continue_with(run_dir: str, checkpoint: str, overrides: dict, iterations: int) -> list[dict]:
    from hetmarl.config_text import set_key

    cfg, state, _ = load_run(run_dir, checkpoint)
    cfg = copy.deepcopy(cfg)
    for key, value in overrides.items():
        set_key(cfg, key, value)
    cfg.validate()
    trainer = Trainer(cfg)
    trainer.load_state_dict(state)
    if "ppo.lr" in overrides:
        for group in trainer.optimizer.param_groups:
            group["lr"] = cfg.ppo.lr
    return [trainer.run_iteration() for _ in range(iterations)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("--checkpoint", default="last")
    ap.add_argument("--iterations", type=int, default=12)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = ap.parse_args()
    print(f"machine: {describe()}")
    _, state, path = load_run(args.run_dir, args.checkpoint)
    print(f"{args.run_dir} from {path.name} (iteration {state['iteration']}), {args.iterations} more iterations per variant")
    for name in args.variants:
        rows = continue_with(args.run_dir, args.checkpoint, VARIANTS[name], args.iterations)
        pos = " ".join(f"{r['rollout/pos_rew']:.2f}" for r in rows)
        succ = " ".join(f"{r['rollout/success']:.2f}" for r in rows)
        print(f"{name:15s} pos_rew: {pos}")
        print(f"{'':15s} success: {succ}")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
