"""One BenchMARL training, driven by a JSON spec: the peer side of ``vs_peer.py``.

This script runs inside the peer's own virtual environment (BenchMARL with its torchrl), never
in hetmarl's; ``vs_peer.py`` builds that environment and writes the spec. It trains BenchMARL's
IPPO with its GNN model (a ``GraphConv`` layer over the full team graph, then an MLP), with or
without parameter sharing, and writes one CSV row per iteration:

    iteration, frames, reward_mean, success, entropy, wall_s, collect_s

``reward_mean`` is the mean undiscounted return per agent of the episodes that ended in the
iteration's batch, the quantity hetmarl logs as ``rollout/reward_mean``; ``success`` is the
fraction of those episodes in which hetmarl's success signal held at some step (empty where the
scenario has none); ``entropy`` is that of the policy's Gaussian before the tanh, summed over
action dimensions and averaged over the batch's agents and steps, as hetmarl logs
``train/entropy`` (empty where the batch holds no scale).

The scenario is built exactly as hetmarl builds it (VMAS's own, or hetmarl's subclass named by
the registry, imported from ``src``), with two additions that only report: the success signal is
copied into ``info()``, and scenarios whose batched ``done()`` is wrong run their full episodes,
as hetmarl runs them.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import sys
import time
from pathlib import Path

import torch
from benchmarl.experiment.callback import Callback


def scenario_object(spec: dict):
    """The VMAS scenario instance, with hetmarl's success signal in its info."""
    from vmas.scenarios import load

    factory = spec["factory"]
    if factory:
        module, _, attr = factory.partition(":")
        scenario = getattr(importlib.import_module(module), attr)()
    else:
        scenario = load(f"{spec['scenario']}.py").Scenario()
    success = spec["success"]
    base_info = scenario.info

    def info(agent):
        out = dict(base_info(agent))
        if success == "goal_reached":
            out["hetmarl_success"] = scenario.goal_reached.float()
        elif success == "passed":
            out["hetmarl_success"] = out["passed"].float().reshape(-1)
        return out

    scenario.info = info
    if success == "passed":  # joint_passage*'s done() is true only when every env is done
        scenario.done = lambda: torch.zeros(scenario.world.batch_dim, dtype=torch.bool, device=scenario.world.device)
    return scenario


def make_task(spec: dict):
    """A BenchMARL VMAS task whose scenario object is built as hetmarl builds it."""
    from benchmarl.environments.vmas.common import VmasClass
    from torchrl.envs.libs.vmas import VmasEnv

    global HetmarlScenarioTask

    class HetmarlScenarioTask(VmasClass):  # module level, so that BenchMARL can pickle the task
        def get_env_fun(self, num_envs, continuous_actions, seed, device):
            return lambda: VmasEnv(
                scenario=scenario_object(spec),
                num_envs=num_envs,
                continuous_actions=continuous_actions,
                seed=seed,
                device=device,
                categorical_actions=True,
                clamp_actions=True,
                max_steps=spec["max_steps"],
                **spec["kwargs"],
            )

        def max_steps(self, env):
            return spec["max_steps"]

        @staticmethod
        def env_name():
            return "vmas"

    HetmarlScenarioTask.__qualname__ = "HetmarlScenarioTask"
    return HetmarlScenarioTask(name=spec["scenario"].upper(), config={"max_steps": spec["max_steps"]})


class Recorder(Callback):
    """A BenchMARL callback that writes one CSV row per iteration (collection, then training)."""

    def __init__(self, path: Path):
        super().__init__()
        self.path = path
        self.iteration, self.frames = 0, 0
        self.row: list = []
        self.collect_started = time.perf_counter()

    def __getstate__(self):  # BenchMARL pickles its callbacks with the experiment's config
        return {"path": self.path}

    def on_setup(self):
        with self.path.open("w", newline="") as f:
            csv.writer(f).writerow(["iteration", "frames", "reward_mean", "success", "entropy", "wall_s", "collect_s"])

    def on_batch_collected(self, batch):
        now = time.perf_counter()
        group = next(iter(self.experiment.group_map))
        done = batch.get(("next", "done")).squeeze(-1)  # [E, T]
        returns = batch.get(("next", group, "episode_reward")).squeeze(-1)  # [E, T, A]
        self.frames += done.numel()
        self.iteration += 1
        reward = float(returns[done].mean()) if done.any() else float("nan")
        success = ""
        key = ("next", group, "info", "hetmarl_success")
        if key in batch.keys(include_nested=True, leaves_only=True):
            held = batch.get(key).reshape(*done.shape, -1)[..., 0] > 0.5  # [E, T]
            ever = torch.zeros(done.shape[0], dtype=torch.bool)
            finished = []
            for t in range(done.shape[1]):
                ever |= held[:, t]
                finished.append(ever[done[:, t]].clone())
                ever[done[:, t]] = False
            ended = torch.cat(finished)
            success = f"{float(ended.float().mean()):.4f}" if len(ended) else ""
        entropy = ""
        if (group, "scale") in batch.keys(include_nested=True, leaves_only=True):
            from hetmarl.ppo.distributions import entropy as gaussian_entropy  # hetmarl's own formula

            log_scale = batch.get((group, "scale")).log()  # [E, T, A, act_dim]
            entropy = f"{float(gaussian_entropy(log_scale).mean()):.4f}"
        self.row = [self.iteration, self.frames, f"{reward:.6g}", success, entropy, now - self.collect_started]

    def on_train_end(self, training_td, group):
        now = time.perf_counter()
        *head, collect_s = self.row
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([*head, f"{now - self.collect_started:.3f}", f"{collect_s:.3f}"])
        self.collect_started = now


def evaluate(experiment, spec: dict, path: Path) -> None:
    """The final policy with mean actions and no observation noise over ``eval_rounds`` resets of
    ``eval_envs`` environments, as ``hetmarl eval`` plays a run: mean return per agent and success."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    quiet = {**spec, "kwargs": {k: v for k, v in spec["kwargs"].items() if k != "obs_noise"}}
    returns, successes = [], []
    group = next(iter(experiment.group_map))
    for r in range(spec["eval_rounds"]):
        env = make_task(quiet).get_env_fun(spec["eval_envs"], True, 10_000 + r, "cpu")()
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = env.rollout(spec["max_steps"], policy=experiment.policy, auto_reset=True, break_when_any_done=False)
        # Each environment's reward up to its first termination, as hetmarl counts an episode: the
        # rollout goes on stepping an environment that is done (nothing resets it).
        done = td.get(("next", "done")).reshape(*td.batch_size)  # [E, T]
        alive = torch.cat([torch.ones_like(done[:, :1]), ~done[:, :-1]], dim=1).cumprod(dim=1)
        reward = td.get(("next", group, "reward")).squeeze(-1)  # [E, T, A]
        returns.append((reward * alive.unsqueeze(-1)).sum(1).mean(-1))  # [E]
        key = ("next", group, "info", "hetmarl_success")
        if key in td.keys(include_nested=True, leaves_only=True):
            successes.append((td.get(key).reshape(*td.batch_size, -1)[..., 0] > 0.5).any(1))
        env.close()
    result = {"episodes": spec["eval_rounds"] * spec["eval_envs"], "reward_mean": float(torch.cat(returns).mean())}
    result["success"] = float(torch.cat(successes).float().mean()) if successes else None
    path.write_text(json.dumps(result))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("spec", type=Path, help="the JSON spec vs_peer.py writes")
    parser.add_argument("out", type=Path, help="CSV file to write")
    args = parser.parse_args()
    spec = json.loads(args.spec.read_text())
    sys.path.insert(0, spec["src"])
    torch.set_num_threads(spec["threads"])

    from benchmarl.algorithms import IppoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import GnnConfig, MlpConfig, SequenceModelConfig
    from torch import nn
    from torch_geometric.nn.conv import GraphConv

    experiment_config = ExperimentConfig.get_from_yaml()
    n_envs = spec["n_envs"]
    for key, value in {
        "sampling_device": "cpu",
        "train_device": "cpu",
        "buffer_device": "cpu",
        "share_policy_params": spec["share"],
        "gamma": spec["gamma"],
        "lr": spec["lr"],
        "clip_grad_norm": spec["max_grad_norm"] is not None,
        "clip_grad_val": spec["max_grad_norm"],
        "max_n_iters": spec["iterations"],
        "max_n_frames": None,
        "on_policy_collected_frames_per_batch": n_envs * spec["max_steps"],
        "on_policy_n_envs_per_worker": n_envs,
        "on_policy_n_minibatch_iters": spec["epochs"],
        "on_policy_minibatch_size": spec["minibatch_size"],
        "evaluation": False,
        "render": False,
        "loggers": [],
        "create_json": False,
        "save_folder": str(args.out.parent),
        "checkpoint_interval": 0,
        "checkpoint_at_end": False,
    }.items():
        setattr(experiment_config, key, value)
    algorithm_config = IppoConfig.get_from_yaml()
    algorithm_config.share_param_critic = spec["share"]
    algorithm_config.clip_epsilon = spec["clip"]
    algorithm_config.lmbda = spec["gae_lambda"]
    algorithm_config.entropy_coef = spec["entropy_coeff"]
    activation = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}[spec["activation"]]
    gnn = GnnConfig(
        topology="full",
        self_loops=False,
        gnn_class=GraphConv,
        gnn_kwargs={"aggr": "add"},
        position_key=None,
        pos_features=0,
        velocity_key=None,
        vel_features=0,
        exclude_pos_from_node_features=False,
        edge_radius=None,
    )
    mlp = MlpConfig(num_cells=[spec["hidden"]], activation_class=activation, layer_class=nn.Linear)
    model_config = SequenceModelConfig(model_configs=[gnn, mlp], intermediate_sizes=[spec["hidden"]])
    recorder = Recorder(args.out)
    experiment = Experiment(
        task=make_task(spec),
        algorithm_config=algorithm_config,
        model_config=model_config,
        critic_model_config=model_config,
        seed=spec["seed"],
        config=experiment_config,
        callbacks=[recorder],
    )
    experiment.run()
    evaluate(experiment, spec, args.out.with_suffix(".eval.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
