"""Scenarios with built-in paper defaults.

Any VMAS scenario can be trained by name; the paper's come with the settings of the
original runs (episode length, kwargs, training noise), a declared observation layout and a
success signal. Add a scenario here by adding one ``ScenarioSpec``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ScenarioSpec:
    name: str
    """Scenario name: a VMAS scenario file, or a hetmarl scenario named by ``factory``."""
    paper: str
    """Where the paper uses it."""
    max_steps: int
    """Episode length of the original runs."""
    factory: str | None = None
    """hetmarl scenario class that builds this scenario, as ``"module:Class"`` (a subclass of
    the VMAS scenario it changes, in ``hetmarl.envs.scenarios``); None: VMAS's own scenario of
    this name."""
    kwargs: dict = field(default_factory=dict)
    """Scenario kwargs of the original runs (on top of VMAS's own defaults)."""
    obs_noise: float = 0.0
    """Training observation noise of the original runs."""
    pos_slice: tuple[int, int] = (0, 2)
    """Absolute position inside each agent's observation."""
    vel_slice: tuple[int, int] = (2, 4)
    """Absolute velocity inside each agent's observation."""
    pos_node_feature: bool = False
    """Whether a copy of the absolute position stays in the node features (with its own noise).
    On where the paper's robots observed their position (give_way: VMAS <= 1.3.3 emitted
    [pos, vel, pos]; 1.5.2 emits [pos, vel], and the model strips the first copy for the edges)."""
    success: str | None = None
    """Success signal: 'goal_reached' (scenario attribute), 'passed' (info key) or None."""
    episode_metrics: tuple[str, ...] = ()
    """Per-step info entries summed over each episode and logged as ``rollout/<name>``."""
    success_metrics: tuple[str, ...] = ()
    """Per-step info entries summed over each episode like ``episode_metrics`` but averaged over
    the successful episodes only (NaN when none succeeded): values a scenario reports on the step
    of success, e.g. the rod's orientation when it crosses."""
    departures: tuple[str, ...] = ()
    """How and why the built-in defaults depart from VMAS 1.5.2's (shown by ``hetmarl scenarios``)."""
    eval_rounds: int = 1
    """Seeded resets an evaluation spreads its episodes over. Some scenarios draw randomness once
    per reset for the whole batch (het_mass its masses, give_way its spawn noise); several
    resets let an evaluation see several draws."""
    discarded_actions: tuple[int, ...] = ()
    """Action dimensions the scenario sets to zero before its world sees them (het_mass: y, its
    masses move along x); ``world_actions`` leaves them out of the actions that reach the world."""
    fast: dict[str, Any] = field(default_factory=dict)
    """Overrides of the ``fast`` preset for this scenario (tuned for wall-clock). Its
    ``train.iterations`` is the scenario's training budget: the one place that owns it, used by
    ``hetmarl train`` and by the quick scale of ``hetmarl reproduce``."""


# Used for scenarios without a spec: VMAS puts position then velocity first in most of them.
GENERIC_MAX_STEPS = 200

SCENARIOS: dict[str, ScenarioSpec] = {
    spec.name: spec
    for spec in (
        ScenarioSpec(
            name="het_mass",
            paper="Scenario A (Fig. 3): two masses on a line, the light one should push",
            max_steps=200,
            # Its masses are drawn once per reset for the whole batch, and the return depends on
            # the draw: an evaluation needs many draws (docs/results/long_runs_het_mass.md).
            eval_rounds=100,
            discarded_actions=(1,),  # VMAS's process_action zeroes the y force
            fast={"ppo.batch_size": 12_000, "ppo.minibatch_size": 4_000, "ppo.epochs": 8, "train.iterations": 40},
        ),
        ScenarioSpec(
            name="give_way",
            paper="Scenario B (Fig. 4, 8): corridor where one robot must give way",
            max_steps=500,
            # The original training script: final_reward 0.005 and observation noise 0.05.
            # Appendix B: collisions between the robots cost from the start (the deployed run
            # used -0.1); collisions at the recesses come later, with the curriculum.
            kwargs={"final_reward": 0.005, "mirror_passage": False, "agent_collision_penalty": -0.1},
            obs_noise=0.05,
            pos_node_feature=True,
            success="goal_reached",
            eval_rounds=4,
            episode_metrics=("pos_rew", "final_rew", "agent_collision_rew", "obstacle_collision_rew"),
            # HetGPPO solves it at iterations 20-51 (3 seeds) without the robot-collision penalty,
            # and not within 120 with it (docs/give_way_plateau.md).
            fast={"train.iterations": 120},
        ),
        ScenarioSpec(
            name="give_way_paper",
            factory="hetmarl.envs.scenarios:GiveWay",
            paper="Scenario B as Fig. 4 trained it: the paper-era (VMAS aamas, 2022-10) give_way",
            max_steps=200,
            kwargs={
                "pos_shaping_factor": 100.0,
                "final_reward": 200.0,
                "done_on_completion": True,
                "v_range": 1.0,
                "a_range": 2.0,
                "linear_friction": 0.0,
                "min_input_norm": 0.0,
                "dt": 0.1,
                "drag": 0.1,
                "agent_mass": 2.0,
                "agent_radius": 0.175,
                "controller_params": [4.0, 1.25, 0.001],
                "mirror_passage": True,
            },
            pos_node_feature=True,
            success="goal_reached",
            eval_rounds=4,
            episode_metrics=("pos_rew", "final_rew", "agent_collision_rew", "obstacle_collision_rew"),
            # One paper iteration was one 30 000-frame batch, as the fast preset's; Fig. 4 ran 300.
            fast={"train.iterations": 150},  # 4.5 M frames: half what GPPO needed in the paper
            departures=(
                "pos_shaping_factor 100, final_reward 200, done_on_completion: the paper-era reward, "
                "shaping x100 and a 200 bonus paid once, as the episode ends when both robots are on "
                "their goals; a scripted give-way scores about 1045 per agent, hence Fig. 4's "
                "'reward > 700' (per agent: VMAS's RLlib wrapper averaged the agents' rewards)",
                "v_range 1, a_range 2, linear_friction 0, drag 0.1, dt 0.1, agent_mass 2, "
                "agent_radius 0.175, controller_params [4, 1.25, 0.001], min_input_norm 0: the "
                "paper-era robots (1.5.2's are tuned for the real ones: 0.5 m/s, force 1.1, friction "
                "0.1, no drag, dt 0.05, mass 1, radius 0.16, PID [2, 6, 0.002], a 0.08 dead zone); "
                "the scripted give-way takes about 100 steps instead of about 280",
                "mirror_passage: two recesses, as the paper describes; 200-step episodes and no training noise, as Fig. 4 was trained",
                "kept from 1.5.2: the map (recesses 0.48 deep and goals 0.225 from the end walls; "
                "paper-era 0.4 and 0.15), the +-0.02 spawn noise, and success as both robots on "
                "their goals at once (the paper-era reward counted each goal once reached)",
            ),
        ),
        ScenarioSpec(
            name="joint_passage_size",
            factory="hetmarl.envs.scenarios:JointPassageSize",
            paper="Fig. 6: two robots of different sizes joined by a rod cross two gaps",
            max_steps=300,
            kwargs={
                "collision_reward": -0.1,
                "use_vel_controller": True,
                "u_range": 0.5,
                "wall_collision_all_agents": True,
            },
            success="passed",
            episode_metrics=("pos_rew", "rot_rew", "collision_rew"),
            success_metrics=("crossing_rot",),
            fast={"train.iterations": 100},
            departures=(
                "collision_reward -0.1: the authors' script (1.5.2's 0 leaves nothing to deter a vertical crossing)",
                "use_vel_controller with u_range 0.5: the paper-era robots were velocity-controlled at 0.5 (1.5.2: raw forces, range 1)",
                "wall_collision_all_agents: every robot's wall contacts cost, as in the paper-era "
                "code (1.5.2 counts only the last robot's)",
                "plain VMAS 1.5.2: --set env.kwargs.collision_reward=0 --set env.kwargs.use_vel_controller=false "
                "--set env.kwargs.u_range=1 --set env.kwargs.wall_collision_all_agents=false",
            ),
        ),
        ScenarioSpec(
            name="joint_passage",
            paper="Fig. 7: identical robots, asymmetric package, trained with observation noise",
            max_steps=300,
            success="passed",
            episode_metrics=("pos_rew", "rot_rew", "collision_rew"),
            fast={"train.iterations": 40},  # fewer: its simulator step is the slowest of the built-in scenarios
        ),
        ScenarioSpec(
            name="navigation",
            factory="hetmarl.envs.scenarios:Navigation",
            paper="not in the paper: n_agents robots each reach their own goal; big teams with env.comm_range",
            max_steps=GENERIC_MAX_STEPS,  # as before it was registered: VMAS sets no episode length
            # 1 agent per m²: VMAS's own +-1 m square at its default 4 agents, growing with the team.
            kwargs={"spawn_density": 1.0},
            success="goal_reached",
            episode_metrics=("pos_rew", "final_rew"),
            fast={"train.iterations": 60},  # the fast preset's own fallback; not tuned on navigation
            departures=(
                "spawn_density 1: above 4 agents the spawn square grows to +-sqrt(n_agents)/2 m "
                "(1.5.2: +-1 m for any team, which cannot place 32 agents and their goals 0.25 m apart); "
                "plain VMAS 1.5.2: --set env.kwargs.spawn_density=null",
                "success: every agent within its radius of its goal, the condition that ends the episode",
            ),
        ),
    )
}


def world_actions(spec: ScenarioSpec, act_sizes: list[int], act_dim: int) -> list[list[bool]]:
    """``[A][act_dim]``: whether each agent's action dimension reaches the world: within that
    agent's own action size (the policy pads to the team's largest) and not discarded."""
    return [[k < size and k not in spec.discarded_actions for k in range(act_dim)] for size in act_sizes]


def spec_for(name: str) -> ScenarioSpec:
    """The built-in spec, or a generic one for any other VMAS scenario."""
    if name in SCENARIOS:
        return SCENARIOS[name]
    return ScenarioSpec(name=name, paper="-", max_steps=GENERIC_MAX_STEPS)


def scenario_defaults(name: str, preset: str) -> dict[str, Any]:
    """Flat config keys that the scenario sets before the user's file and overrides."""
    spec = spec_for(name)
    defaults: dict[str, Any] = {
        "env.max_steps": spec.max_steps,
        "env.obs_noise": spec.obs_noise,
        "env.pos_slice": list(spec.pos_slice),
        "env.vel_slice": list(spec.vel_slice),
        "env.pos_node_feature": spec.pos_node_feature,
    }
    defaults.update({f"env.kwargs.{k}": v for k, v in spec.kwargs.items()})
    if preset == "fast":
        defaults.update(spec.fast)
    return defaults
