"""Scenarios with built-in paper defaults.

Any VMAS scenario can be trained by name; the four of the paper come with the settings of the
original runs (episode length, kwargs, training noise), a declared observation layout and a
success signal. Add a scenario here by adding one ``ScenarioSpec``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ScenarioSpec:
    name: str
    """VMAS scenario name."""
    paper: str
    """Where the paper uses it."""
    max_steps: int
    """Episode length of the original runs."""
    kwargs: dict = field(default_factory=dict)
    """Scenario kwargs of the original runs (on top of VMAS's own defaults)."""
    obs_noise: float = 0.0
    """Training observation noise of the original runs."""
    pos_slice: tuple[int, int] = (0, 2)
    """Absolute position inside each agent's observation."""
    vel_slice: tuple[int, int] = (2, 4)
    """Absolute velocity inside each agent's observation."""
    success: str | None = None
    """Success signal: 'goal_reached' (scenario attribute), 'passed' (info key) or None."""
    episode_metrics: tuple[str, ...] = ()
    """Per-step info entries summed over each episode and logged as ``rollout/<name>``."""
    eval_rounds: int = 1
    """Seeded resets an evaluation spreads its episodes over. Some scenarios draw randomness once
    per reset for the whole batch (het_mass its masses, give_way its spawn noise); several
    resets let an evaluation see several draws."""
    fast: dict[str, Any] = field(default_factory=dict)
    """Overrides of the ``fast`` preset for this scenario (tuned for wall-clock)."""


SCENARIOS: dict[str, ScenarioSpec] = {
    spec.name: spec
    for spec in (
        ScenarioSpec(
            name="het_mass",
            paper="Scenario A (Fig. 3): two masses on a line, the light one should push",
            max_steps=200,
            eval_rounds=10,
            fast={"ppo.batch_size": 12_000, "ppo.minibatch_size": 4_000, "ppo.epochs": 8, "train.iterations": 40},
        ),
        ScenarioSpec(
            name="give_way",
            paper="Scenario B (Fig. 4, 8): corridor where one robot must give way",
            max_steps=500,
            # The original training script: final_reward 0.005 and observation noise 0.05.
            kwargs={"final_reward": 0.005, "mirror_passage": False},
            obs_noise=0.05,
            success="goal_reached",
            eval_rounds=4,
            episode_metrics=("pos_rew", "final_rew", "agent_collision_rew", "obstacle_collision_rew"),
            fast={"train.iterations": 80},
        ),
        ScenarioSpec(
            name="joint_passage_size",
            paper="Fig. 6: two robots of different sizes joined by a rod cross two gaps",
            max_steps=300,
            success="passed",
            episode_metrics=("pos_rew", "rot_rew", "collision_rew"),
            fast={"train.iterations": 150},
        ),
        ScenarioSpec(
            name="joint_passage",
            paper="Fig. 7: identical robots, asymmetric package, trained with observation noise",
            max_steps=300,
            success="passed",
            episode_metrics=("pos_rew", "rot_rew", "collision_rew"),
            fast={"train.iterations": 150},
        ),
    )
}

# Used for scenarios without a spec: VMAS puts position then velocity first in most of them.
GENERIC_MAX_STEPS = 200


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
    }
    defaults.update({f"env.kwargs.{k}": v for k, v in spec.kwargs.items()})
    if preset == "fast":
        defaults.update(spec.fast)
    return defaults
