"""Speed figures for give_way: raw simulator vs our collection, and paper-preset iterations.

    python benchmarks/bench_speed.py [--repeats 3] [--iterations 3] [--models gppo hetgppo]
                                     [--set key=value ...] [--compare key=value ...]

Prints, at the paper preset's number of environments (60 000 steps / 500 = 120 envs):
  - raw VMAS env-steps/s (random actions, no policy), with the exact physics speed-ups that
    every TeamEnv uses (envs/physics.py) and with VMAS's step unmodified, and their ratio
  - the trainer's collection frames/s (policy forward + sampling + storage) and its ratio to raw
  - wall time of one paper-preset iteration, split into collection and update, per model
Medians over repeats; raw and collection are measured alternately in one process so that the
ratio is side by side, and the paper iterations of every model alternate too, so that
hetgppo / gppo is a side-by-side ratio. Threads: 1 (the trainer's default).

``--compare KEY=VALUE ...`` adds a variant of every model with those config keys (e.g.
``model.edge_layers=0``, the raw edge features without the edge encoder); repeat it for more
variants (``--compare train.precision=bf16 --compare train.compile=true``). Every variant's
iterations alternate with the default's and the other models', each trainer first runs ``--warmup`` untimed iterations
(torch.compile compiles in its first; that time is printed), and the ratio variant / default is
printed per model. ``--profile`` adds a breakdown of one minibatch step of the update (forward,
loss, backward, clip, Adam), with the GFLOP/s of its matrix products against what this machine's
products of that shape reach right now (float32 and bf16), per variant.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hetmarl.envs import TeamEnv
from hetmarl.machine import bf16_native, describe, product_rates, seconds_per_call
from hetmarl.models import build_model
from hetmarl.models.layers import ACTIVATIONS
from hetmarl.ppo import collect
from hetmarl.ppo.update import clip_gradients, ppo_loss, split_parameters, update
from hetmarl.presets import resolve_config
from hetmarl.threads import torch_threads, usable_cores
from hetmarl.training import Trainer
from hetmarl.training.sizing import num_envs_for


def raw_steps_per_s(env: TeamEnv, steps: int) -> float:
    """VMAS alone: random in-range actions straight into the simulator."""
    vmas_env = env.env
    vmas_env.reset()
    u = env.u_range[:, 0]
    actions = [(torch.rand(env.num_envs, env.act_sizes[i], device=env.device) * 2 - 1) * u[i] for i in range(env.n_agents)]
    t = time.perf_counter()
    for _ in range(steps):
        vmas_env.step(actions)
    return steps * env.num_envs / (time.perf_counter() - t)


def collect_frames_per_s(env: TeamEnv, model, steps: int) -> float:
    g = torch.Generator(device=env.device).manual_seed(0)
    t = time.perf_counter()
    collect(env, model, steps, g)
    return steps * env.num_envs / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=3, help="paper iterations timed per model")
    ap.add_argument("--models", nargs="+", default=["gppo", "hetgppo"])
    ap.add_argument("--steps", type=int, default=200, help="steps per raw/collection measurement")
    ap.add_argument("--hidden", type=int, default=None, help="model width (default: the config default)")
    ap.add_argument("--update-threads", type=int, default=None, help="threads of the update (default: every usable core)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda: simulation and learning on that device")
    ap.add_argument("--envs", type=int, default=None, help="environments (default: the paper batch's 120); sets ppo.batch_size")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides of every measurement")
    ap.add_argument("--compare", nargs="+", action="append", default=[], help="overrides of a variant timed side by side (repeatable)")
    ap.add_argument("--warmup", type=int, default=1, help="untimed iterations per trainer first (compilation happens in them)")
    ap.add_argument("--update-only", action="store_true", help="time only the update, every variant on one shared paper batch")
    ap.add_argument("--profile", action="store_true", help="print a breakdown of one minibatch step of the update per variant")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {describe()}")

    extra = list(args.set) + ([f"model.hidden={args.hidden}"] if args.hidden else []) + [f"train.device={args.device}"]
    if args.envs:  # e.g. thousands on a GPU: the batch grows with them, episodes stay whole
        episode = resolve_config("give_way", "paper").env.episode_steps
        extra.append(f"ppo.batch_size={args.envs * episode}")
    if args.update_threads:
        extra.append(f"train.update_threads={args.update_threads}")
    cfg = resolve_config("give_way", "paper", overrides=extra)
    n_envs = num_envs_for(cfg)
    env = TeamEnv(cfg.env, n_envs, device=args.device)
    unmodified = TeamEnv(cfg.env, n_envs, device=args.device, exact_speedups=False)
    print(f"give_way on {args.device}, {n_envs} envs ({cfg.ppo.batch_size} steps per iteration)")
    fast, plain = [], []
    for _ in range(args.repeats):  # alternating, so that the ratio is side by side
        plain.append(raw_steps_per_s(unmodified, args.steps))
        fast.append(raw_steps_per_s(env, args.steps))
    f, p = statistics.median(fast), statistics.median(plain)
    print(f"  raw VMAS, step unmodified {p:8.0f} steps/s | with the exact speed-ups {f:8.0f} steps/s", end="")
    print(f" | time, sped up / unmodified {p / f:.2f}")
    for name in args.models:
        cfg.model.name = name
        model = build_model(cfg.model, env).to(env.device).eval()
        raw, col = [], []
        for _ in range(args.repeats):
            raw.append(raw_steps_per_s(env, args.steps))
            col.append(collect_frames_per_s(env, model, args.steps))
        r, c = statistics.median(raw), statistics.median(col)
        print(f"  {name:8s} raw VMAS {r:8.0f} steps/s | collection {c:8.0f} frames/s | ratio {c / r:.2f}")

    print(
        f"paper-preset iteration (batch {cfg.ppo.batch_size}, minibatch {cfg.ppo.minibatch_size}, "
        f"{cfg.ppo.epochs} epochs, hidden {cfg.model.hidden}), median of {args.iterations}:"
    )
    if args.profile:
        rows = cfg.ppo.minibatch_size * env.n_agents  # a layer's product folds agents into the rows
        threads = cfg.train.update_threads or usable_cores()
        print(f"  this machine now: {product_gauge(rows, cfg.model.hidden, threads)}")
        print(f"  this machine now: {activation_gauge(rows, cfg.model.hidden, threads, cfg.model.activation)}")
    variants = {"default": []} | {" ".join(o): list(o) for o in args.compare}
    if args.update_only:
        for name in args.models:
            time_updates(name, extra, variants, args.iterations, args.profile)
        return
    # Every model and variant is built first and their iterations alternate, so that all of them
    # see the same machine load and the ratios between models are side by side too.
    trainers = {
        (name, v): Trainer(resolve_config("give_way", "paper", overrides=[f"model.name={name}", *extra, *o]))
        for name in args.models
        for v, o in variants.items()
    }
    print(f"  (update on {next(iter(trainers.values())).update_threads} thread(s); the models' and variants' iterations alternate)")
    for (name, v), trainer in trainers.items():
        t = time.perf_counter()
        for _ in range(args.warmup):
            trainer.run_iteration()
        if args.warmup:
            print(f"  {name} {v}: {args.warmup} warm-up iteration(s) {time.perf_counter() - t:.1f} s")
    times: dict[tuple[str, str], list] = {key: [] for key in trainers}
    for _ in range(args.iterations):
        for key, trainer in trainers.items():
            m = trainer.run_iteration()
            times[key].append((m["time/collect_s"] + m["time/update_s"], m["time/collect_s"], m["time/update_s"]))
    per_model: dict[tuple[str, str], float] = {}
    for name in args.models:
        for v in variants:
            total, col, upd = (statistics.median(x) for x in zip(*times[name, v]))
            per_model[name, v] = total
            label = name if v == "default" else f"{name} + {v}"
            frames = cfg.ppo.batch_size / total
            print(f"  {label:8s} {total:6.1f} s  (collection {col:5.1f} s, update {upd:5.1f} s), {frames:,.0f} frames/s end to end")
        for v in variants:
            if v != "default":
                print(f"  {name}: {v} / default = {per_model[name, v] / per_model[name, 'default']:.2f}")
        if args.profile:
            for v in variants:
                print(f"  {name} {v}: one minibatch step, median of 10: {profile_step(trainers[name, v])}")
    if ("gppo", "default") in per_model and ("hetgppo", "default") in per_model:
        print(f"  hetgppo / gppo = {per_model['hetgppo', 'default'] / per_model['gppo', 'default']:.2f}")


def time_updates(name: str, extra: list[str], variants: dict[str, list[str]], repeats: int, profile: bool) -> None:
    """The update of one paper iteration per variant, all on the same collected batch (collection
    does not depend on these options), alternating so that every variant sees the same load."""
    from hetmarl.ppo import collect, make_batch

    trainers = {v: Trainer(resolve_config("give_way", "paper", overrides=[f"model.name={name}", *extra, *o])) for v, o in variants.items()}
    first = trainers["default"]
    t = time.perf_counter()
    rollout, _ = collect(first.env, first.model, first.cfg.env.episode_steps, torch.Generator(device=first.device).manual_seed(0))
    print(f"  {name}: one paper batch collected in {time.perf_counter() - t:.1f} s; update on {first.update_threads} thread(s)")
    times: dict[str, list[float]] = {v: [] for v in variants}
    for r in range(repeats + 1):  # the first round warms up (torch.compile compiles in it)
        for v, trainer in trainers.items():
            cfg = trainer.cfg
            trainer.model.load_state_dict(first.model.state_dict())  # every variant updates the same network
            trainer.model.train()
            t = time.perf_counter()
            with torch_threads(trainer.update_threads):
                batch = make_batch(rollout, cfg.ppo)
                shuffle = torch.Generator().manual_seed(r)
                update(trainer.model, trainer.optimizer, batch, cfg.ppo, trainer.kl_coeff, shuffle, None, trainer.loss_fn)
            elapsed = time.perf_counter() - t
            if r == 0:
                print(f"  {name} {v}: first update (warm-up) {elapsed:.1f} s")
            else:
                times[v].append(elapsed)
    base = statistics.median(times["default"])
    for v, ts in times.items():
        print(f"  {name} {v:40s} update {statistics.median(ts):6.1f} s   ratio to default {statistics.median(ts) / base:.2f}")
    if profile:
        for v, trainer in trainers.items():
            print(f"  {name} {v}: one minibatch step, median of 10: {profile_step(trainer)}")
        print(f"  {name} default: where 5 minibatch steps spend their CPU time (torch.profiler, self time)")
        print(top_ops(first))


def one_minibatch(trainer: Trainer):
    """A minibatch of the trainer's own rollout, and its KL coefficient as the update passes it."""
    from hetmarl.ppo import make_batch

    cfg = trainer.cfg
    steps_needed = cfg.ppo.minibatch_size // trainer.env.num_envs + 1  # one minibatch's worth
    rollout, _ = collect(trainer.env, trainer.model, steps_needed, torch.Generator(device=trainer.device).manual_seed(0))
    batch = make_batch(rollout, cfg.ppo)
    mb = batch.take(torch.arange(min(cfg.ppo.minibatch_size, len(batch)), device=batch.obs.device))
    coeff = trainer.kl_coeff.float().to(trainer.device) if len(trainer.kl_coeff) > 1 else float(trainer.kl_coeff[0])
    return mb, coeff


def top_ops(trainer: Trainer, rows: int = 8) -> str:
    """The operators that take a minibatch step's time, by self CPU time."""
    from torch.profiler import ProfilerActivity, profile

    cfg = trainer.cfg
    mb, coeff = one_minibatch(trainer)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(5):
            loss, _ = trainer.loss_fn(trainer.model, mb, cfg.ppo, coeff)
            trainer.optimizer.zero_grad(set_to_none=True)
            loss.backward()
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=rows)


def profile_step(trainer: Trainer, steps: int = 10) -> str:
    """Where one minibatch step of the update goes: forward + loss, backward, clip, Adam (ms)."""
    cfg = trainer.cfg
    mb, coeff = one_minibatch(trainer)
    per_agent, shared = split_parameters(trainer.model)
    phases: list[list[float]] = []
    trainer.model.train()
    with torch_threads(trainer.update_threads):
        for _ in range(steps + 2):
            t0 = time.perf_counter()
            loss, _ = trainer.loss_fn(trainer.model, mb, cfg.ppo, coeff)
            t1 = time.perf_counter()
            trainer.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            t2 = time.perf_counter()
            clip_gradients(per_agent, shared, cfg.ppo.max_grad_norm)
            t3 = time.perf_counter()
            trainer.optimizer.step()
            phases.append([t1 - t0, t2 - t1, t3 - t2, time.perf_counter() - t3])
    med = [1000 * statistics.median(p) for p in zip(*phases[2:])]
    flops = step_flops(trainer, mb, coeff)
    # The products' own time at the rate this machine reaches for the layers' shape right now: in
    # bf16 where the hardware has it (what a bf16 step could approach), float32 otherwise.
    rows = cfg.ppo.minibatch_size * trainer.env.n_agents
    fp32, bf16 = product_rates(rows, cfg.model.hidden, trainer.update_threads)
    native = bf16_native(trainer.device)
    rate, rate_name = (bf16, "bf16") if native else (fp32, "float32")
    products_ms = flops / rate / 1e6
    return (
        f"forward+loss {med[0]:.1f} ms, backward {med[1]:.1f} ms, clip {med[2]:.1f} ms, Adam {med[3]:.1f} ms, total {sum(med):.1f} ms; "
        f"products {flops / 1e9:.2f} GFLOP, {flops / (med[0] + med[1]) / 1e6:.0f} GFLOP/s over forward and backward; "
        f"the products alone at this machine's {rate_name} rate ({rate:.0f} GFLOP/s): {products_ms:.1f} ms, "
        f"step / products = {sum(med) / products_ms:.1f} (float32 rate {fp32:.0f} GFLOP/s: {sum(med) / (flops / fp32 / 1e6):.1f})"
    )


def step_flops(trainer: Trainer, mb, coeff) -> float:
    """FLOPs of the matrix products in one minibatch's loss and its backward pass (what
    ``torch.utils.flop_counter`` counts: matmuls, not the elementwise work around them)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        loss, _ = ppo_loss(trainer.model, mb, trainer.cfg.ppo, coeff)
        loss.backward()
    trainer.optimizer.zero_grad(set_to_none=True)
    return float(counter.get_total_flops())


def product_gauge(rows: int, width: int, threads: int) -> str:
    """How fast this machine multiplies matrices of the update's shape right now, in float32 and
    bf16: the compute counterpart of the raw-VMAS figure, to read a step's GFLOP/s against."""
    fp32, bf16 = product_rates(rows, width, threads)
    return f"[{rows}, {width}] x [{width}, {width}] products: float32 {fp32:.0f} GFLOP/s, bf16 {bf16:.0f} GFLOP/s"


def activation_gauge(rows: int, width: int, threads: int, activation: str) -> str:
    """The model's activation over a tensor of the update's shape, in float32 and bf16: under
    bf16 autocast the activations run in bf16, and on some CPUs an activation is far slower there
    (tanh, the paper's, 4.4-5.5 x float32 on the development machine) than the products gain."""
    fn = ACTIVATIONS[activation]()
    ms = []
    with torch_threads(threads):
        for dtype in (torch.float32, torch.bfloat16):
            x = torch.randn(rows, width, dtype=dtype)
            ms.append(1000 * seconds_per_call(fn, x))
    return f"{activation} of [{rows}, {width}]: float32 {ms[0]:.2f} ms, bf16 {ms[1]:.2f} ms ({ms[1] / ms[0]:.1f} x)"


if __name__ == "__main__":
    main()
