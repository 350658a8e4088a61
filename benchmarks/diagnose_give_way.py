"""Where a give_way team is stuck: per-robot figures of one training-like rollout of a checkpoint.

    python benchmarks/diagnose_give_way.py RUN_DIR [--checkpoint last|best|FILE] [--envs 60]
    python benchmarks/diagnose_give_way.py RUN_DIR --trace 25

Plays one episode in every env with *sampled* actions (as training collects them) and prints,
per robot: the fraction of its goal distance covered, whether it ends on its goal, its final
position (y > 0.2 is inside the recess above the corridor), the policy's action std and mean
commanded speed in m/s, and the fraction of steps whose command falls inside the velocity
controller's dead zone (give_way zeroes commands with norm < ``min_input_norm``, 0.08 m/s), in
the whole episode and in the steps after the other robot reached its goal, and the fraction of
steps whose mean action (as executed) is saturated (|mean| > 0.95 in some component; with a
squashed_mean policy the squashing's gradient all but vanishes there). A robot parked in
the recess whose commands sit in the dead zone gets no reward signal from exploring, which is
one of the explanations of the plateau at a per-agent return of about 6.2 tested in
docs/give_way_plateau.md.

``--trace N`` instead plays one episode with mean actions and no observation noise (as ``hetmarl
eval`` does) and prints every N steps, per robot: its x, whether it is on its goal, its command
(m/s), the policy's std there (m/s, before the squash) and the critic's value of its
observation. A team that reaches both goals and leaves them shows it there, and so does a critic
that values the states on the way out above the goal.
"""

from __future__ import annotations

import argparse

import torch

from hetmarl.envs import TeamEnv
from hetmarl.evaluate import EVAL_SEED, load_run, policy_for
from hetmarl.machine import describe
from hetmarl.ppo import distributions as D


def goal_distance(agent) -> torch.Tensor:
    """``[E]``: each env's distance from ``agent`` to its goal."""
    return torch.linalg.vector_norm(agent.state.pos - agent.goal.state.pos, dim=-1)


@torch.no_grad()
def diagnose(run_dir: str, checkpoint: str = "last", envs: int = 60) -> dict:
    cfg, state, path = load_run(run_dir, checkpoint)
    env = TeamEnv(cfg.env, num_envs=envs, seed=EVAL_SEED)
    model = policy_for(cfg, state, env)
    scen = env.env.scenario
    env.seed(EVAL_SEED)
    obs = env.reset()
    agents = env.agents
    start = torch.stack([goal_distance(a) for a in agents], -1)
    v_range = float(env.u_range[0, 0])
    dead = float(scen.min_input_norm)
    generator = torch.Generator().manual_seed(EVAL_SEED)
    on_goal_at = torch.full((envs, env.n_agents), -1)
    speeds, in_dead, stds, saturated, ret = [], [], [], [], torch.zeros(envs, env.n_agents)
    for t in range(cfg.env.max_steps):
        mean, log_std, _ = model(obs)
        action = D.executed(model, D.sample(mean, log_std, generator))
        command = action.clamp(-1, 1) * v_range  # what the controller receives, m/s
        norm = torch.linalg.vector_norm(command, dim=-1)
        speeds.append(norm)
        in_dead.append(norm < dead)
        stds.append(log_std.exp().mean(-1) * v_range)  # (before the squash, for a tanh_normal policy)
        saturated.append(D.executed(model, mean).abs().amax(-1) > 0.95)  # the mean action at its bound
        obs, reward, _, _, _ = env.step(action)
        ret += reward
        for i, a in enumerate(agents):
            reached = goal_distance(a) < a.goal.shape.radius
            on_goal_at[:, i] = torch.where((on_goal_at[:, i] < 0) & reached, t, on_goal_at[:, i])
    speeds, in_dead, stds, saturated = (torch.stack(x) for x in (speeds, in_dead, stds, saturated))  # [T, E, A]
    final = torch.stack([goal_distance(a) for a in agents], -1)
    steps = torch.arange(cfg.env.max_steps).view(-1, 1)
    rows = []
    for i, a in enumerate(agents):
        other = 1 - i
        after = (on_goal_at[:, other] >= 0).unsqueeze(0) & (steps > on_goal_at[:, other].unsqueeze(0))  # [T, E]
        rows.append(
            {
                "robot": a.name,
                "progress": float((1 - final[:, i] / start[:, i]).mean()),
                "on_goal": float((final[:, i] < a.goal.shape.radius).float().mean()),
                "final_x": float(a.state.pos[:, 0].mean()),
                "final_y": float(a.state.pos[:, 1].mean()),
                "in_recess": float((a.state.pos[:, 1].abs() > 0.2).float().mean()),
                "std_mps": float(stds[..., i].mean()),
                "speed_mps": float(speeds[..., i].mean()),
                "dead_zone": float(in_dead[..., i].float().mean()),
                "dead_zone_after_other_on_goal": float(in_dead[..., i][after].float().mean()) if after.any() else float("nan"),
                "saturated_mean": float(saturated[..., i].float().mean()),
                "saturated_after_other_on_goal": float(saturated[..., i][after].float().mean()) if after.any() else float("nan"),
            }
        )
    return {"run": run_dir, "checkpoint": path.name, "iteration": int(state["iteration"]), "return": float(ret.mean()), "robots": rows}


@torch.no_grad()
def trace(run_dir: str, checkpoint: str, every: int) -> None:
    cfg, state, path = load_run(run_dir, checkpoint)
    cfg.env.obs_noise = 0.0
    env = TeamEnv(cfg.env, num_envs=1, seed=EVAL_SEED)
    model = policy_for(cfg, state, env)
    env.seed(EVAL_SEED)
    obs = env.reset()
    v_range = float(env.u_range[0, 0])
    print(f"{run_dir} {path.name}: one episode, mean actions, no observation noise")
    print("step " + " ".join(f"| {a.name}: x, home, command (m/s), |command|, std, value" for a in env.agents))
    for t in range(cfg.env.max_steps):
        mean, log_std, value = model(obs)
        action = D.executed(model, mean)
        if t % every == 0 or t == cfg.env.max_steps - 1:
            cells = []
            for i, a in enumerate(env.agents):
                home = bool(goal_distance(a)[0] < a.goal.shape.radius)
                command = action[0, i].clamp(-1, 1) * v_range
                speed, std = float(torch.linalg.vector_norm(command)), float(log_std[0, i].exp().mean()) * v_range
                cells.append(
                    f"| {float(a.state.pos[0, 0]):+.2f} {'yes' if home else 'no ':3s} ({float(command[0]):+.2f}, {float(command[1]):+.2f}) "
                    f"{speed:.2f} {std:.2f} {float(value[0, i]):+.2f}"
                )
            print(f"{t:4d} " + " ".join(cells))
        obs, _, _, _, _ = env.step(action)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("--checkpoint", default="last")
    ap.add_argument("--envs", type=int, default=60)
    ap.add_argument("--trace", type=int, metavar="N", help="trace one mean-action episode, printing every N steps")
    args = ap.parse_args()
    print(f"machine: {describe()}")
    torch.set_num_threads(1)
    if args.trace:
        trace(args.run_dir, args.checkpoint, args.trace)
        return
    d = diagnose(args.run_dir, args.checkpoint, args.envs)
    print(f"{d['run']} {d['checkpoint']} (iteration {d['iteration']}): per-agent return {d['return']:.2f} (sampled actions)")
    keys = list(d["robots"][0])[1:]
    print("robot    " + " ".join(f"{k:>12.12s}" for k in keys))
    for r in d["robots"]:
        print(f"{r['robot']:8s} " + " ".join(f"{r[k]:12.3f}" for k in keys))


if __name__ == "__main__":
    main()
