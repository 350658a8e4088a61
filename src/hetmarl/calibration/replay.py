"""One robot of a scenario, replayed in free space through the scenario's own simulator.

``hetmarl calibrate`` needs the simulated response of one robot to a logged sequence of
commands, for many candidate parameter sets. It runs the scenario itself (``TeamEnv`` on the
scenario and kwargs that ``hetmarl train SCENARIO`` would use), so the robot goes through the
very code it is trained on: the control delay queue, the norm clamp of the command, the dead
zone, the PID velocity controller, the force limit, Coulomb friction, drag, the speed clamp and
the sub-stepped integrator. Two things differ from training, both without changing the dynamics:

- **Free space.** The robots are moved far from the map (and from each other), so no wall or
  robot touches the replayed one: VMAS's broad phase then skips every contact. A calibration log
  should be free of contact too.
- **Many candidates at once.** The scenario's ``linear_friction`` and ``a_range`` are one number
  per scenario, and the force limit ``f_range = a_range + linear_friction`` is fixed when the
  world is built. To simulate K candidates in one batch, each environment gets its own friction
  (VMAS accepts a per-environment coefficient) and its own *mass*: the PID force is scaled by the
  mass and friction is ``coefficient x mass``, so the only place mass acts on the free robot is
  the force limit, which a mass of ``m0 * F0 / (a + mu)`` turns into exactly the limit of a robot
  of mass ``m0`` built with ``a_range = a`` (``F0``, ``m0``: the built world's limit and mass).
  The integrator's wind-up cut-off, which VMAS derives from the force limit, is scaled the same
  way. The control delay is applied by shifting each candidate's commands, as the scenario's
  ``dt_delay`` queue does (zeros first). tests/test_calibrate.py checks the batch against the
  scenario built with each candidate's own kwargs.

What touches the simulator's objects (the time step, placing the replayed robot with its
per-environment physics) is ``TeamEnv.dt`` and ``free_robot`` in ``hetmarl.envs.free_robot``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from hetmarl.config import EnvConfig
from hetmarl.envs import SCENARIOS, TeamEnv, check_scenario
from hetmarl.envs.free_robot import free_robot
from hetmarl.envs.physical_attributes import physical_attributes
from hetmarl.envs.team_env import scenario_kwarg_names
from hetmarl.errors import HetmarlError
from hetmarl.presets import resolve_config

# The kwargs the fit sets. Scenarios without all three (and a velocity controller) cannot be calibrated.
FRICTION, ACCEL, DELAY, DRAG = "linear_friction", "a_range", "dt_delay", "drag"
# Where the replayed robots are put: this far (m) beyond the logged motion from anything on the map.
CLEARANCE = 20.0


@dataclass(frozen=True)
class Candidates:
    """K parameter sets, one per simulated environment."""

    a_range: np.ndarray
    """[K] the scenario's ``a_range`` kwarg (with mass 1: the top acceleration beyond friction, m/s^2)."""
    friction: np.ndarray
    """[K] the scenario's ``linear_friction`` kwarg (Coulomb friction, as a deceleration, m/s^2)."""
    delay: np.ndarray
    """[K] control delay in whole simulator steps (the scenario's ``dt_delay``)."""

    def __len__(self) -> int:
        return len(self.a_range)


@dataclass(frozen=True)
class Baseline:
    """The scenario as ``hetmarl train`` would build it, before calibration."""

    scenario: str
    dt: float
    mass: float
    u_range: float
    a_range: float
    friction: float
    delay: int
    drag: float
    drag_is_kwarg: bool


class Replay:
    """Replays one robot of ``scenario`` (with the user's ``--set`` overrides) in free space."""

    def __init__(self, scenario: str, overrides: list[str] | tuple[str, ...] = ()):
        check_scenario(scenario, {})
        cfg = resolve_config(scenario, overrides=list(overrides))  # checks the overrides
        takes = set(scenario_kwarg_names(scenario))
        missing = [k for k in (FRICTION, ACCEL, DELAY) if k not in takes]
        if missing:
            raise HetmarlError(
                f"scenario {scenario} takes no {', '.join(missing)} kwarg, so calibrate cannot set it; "
                f"scenarios it can calibrate: {', '.join(calibratable_scenarios())}"
            )
        kwargs = {**cfg.env.kwargs, DELAY: 0}  # the delay is applied by shifting the commands
        self.drag_is_kwarg = DRAG in takes
        if self.drag_is_kwarg:
            kwargs[DRAG] = 0.0  # the paper's calibration fitted friction with drag held at 0
        # No observation noise: the replay reads the robot's true velocity from its observation.
        self.env_cfg: EnvConfig = replace(cfg.env, kwargs=kwargs, obs_noise=0.0, vel_noise=0.0)
        probe = TeamEnv(self.env_cfg, num_envs=1)
        probe.reset()
        if not probe.scenario_param("use_velocity_controller"):
            raise HetmarlError(
                f"{scenario} with use_velocity_controller=false takes forces, not velocities; calibrate "
                "fits velocity-commanded robots (leave use_velocity_controller at true)"
            )
        robot = physical_attributes(probe)[0]
        self.u_range = float(robot["u_range"])  # type: ignore[arg-type]
        self.mass = float(robot["mass"])  # type: ignore[arg-type]
        self.force_limit = float(robot["f_range"])  # type: ignore[arg-type]
        self.dt = probe.dt
        self.dead_zone = float(probe.scenario_param("min_input_norm"))  # commands below it are zeroed
        self.baseline = Baseline(
            scenario=scenario,
            dt=self.dt,
            mass=self.mass,
            u_range=self.u_range,
            a_range=float(probe.scenario_param(ACCEL)),
            friction=float(probe.scenario_param(FRICTION)),
            delay=int(cfg.env.kwargs.get(DELAY, 0)),
            # The scenario's own drag, before the replay held it at 0.
            drag=float(cfg.env.kwargs.get(DRAG, robot["drag"])),
            drag_is_kwarg=self.drag_is_kwarg,
        )
        self.overrides = list(overrides)

    def run(self, cands: Candidates, commands: np.ndarray, start_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (relative to the start) and velocities ``[K, T, 2]`` after each of the T steps.

        ``commands`` ``[T, 2]`` are in the scenario's action units (give_way: desired velocity,
        m/s); step k applies command ``k - delay`` (none before the first). ``start_vel`` is the
        robot's velocity when the first command is sent; its controller starts at rest.
        """
        k, steps = len(cands), len(commands)
        if np.any(cands.a_range + cands.friction <= 0):
            raise HetmarlError("a_range + linear_friction must be positive (it is the robot's force limit)")
        shifted = np.zeros((k, steps, 2), dtype=np.float32)
        for i, d in enumerate(cands.delay.astype(int)):
            shifted[i, d:] = commands[: steps - d]
        # TeamEnv takes the policy's normalised actions and scales them by u_range.
        normalised = torch.from_numpy(shifted / self.u_range)
        team = TeamEnv(self.env_cfg, num_envs=k)
        obs = team.reset()
        # The farthest the robot can go: VMAS clamps each velocity component to v_range <= u_range.
        speed = max(self.u_range, float(np.abs(start_vel).max(initial=0.0)))
        extent = 2.0 * speed * steps * self.dt
        far = CLEARANCE + extent + float(team.true_positions().abs().max())
        limit = torch.as_tensor(cands.a_range + cands.friction, dtype=torch.float32).unsqueeze(-1)
        free_robot(
            team,
            mass=self.mass * self.force_limit / limit,
            friction=torch.as_tensor(cands.friction, dtype=torch.float32).unsqueeze(-1),
            cutoff_scale=limit / self.force_limit,
            start_vel=torch.as_tensor(start_vel, dtype=torch.float32).expand(k, 2),
            far=far,
        )
        start = team.true_positions()[:, 0].clone()
        pos = torch.zeros(k, steps, 2)
        vel = torch.zeros(k, steps, 2)
        action = torch.zeros(k, team.n_agents, team.act_dim)
        for t in range(steps):
            action[:, 0, :2] = normalised[:, t]
            obs, *_ = team.step(action)
            pos[:, t] = team.true_positions()[:, 0] - start
            vel[:, t] = team.velocities(obs)[:, 0]
        return pos.numpy().astype(np.float64), vel.numpy().astype(np.float64)


def calibratable_scenarios() -> list[str]:
    """The built-in scenarios whose kwargs carry friction, acceleration and delay."""
    return [name for name in SCENARIOS if {FRICTION, ACCEL, DELAY} <= set(scenario_kwarg_names(name))]
