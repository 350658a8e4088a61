"""One robot of a ``TeamEnv`` alone in free space, with its physics set per environment.

``hetmarl calibrate`` replays one robot's logged commands for many candidate parameter sets at
once (``calibration.replay``) this way. It changes VMAS's agent objects, so this module sits with
``team_env``: code above ``envs`` never touches them.
"""

from __future__ import annotations

import torch

from hetmarl.envs.team_env import TeamEnv


def free_robot(
    team: TeamEnv, mass: torch.Tensor, friction: torch.Tensor, cutoff_scale: torch.Tensor, start_vel: torch.Tensor, far: float
) -> None:
    """Make agent 0 a robot alone in free space with per-environment ``[E, 1]`` mass and friction.

    Agent 0 goes ``far`` above the map and every other agent ``far`` below it, at rest: contact is
    then impossible, and VMAS's broad phase skips every pair. The velocity controller is reset,
    its wind-up cut-off (which VMAS derives from the force limit) scaled by ``cutoff_scale``.
    """
    robot, k = team.agents[0], team.num_envs
    robot.mass = mass  # per environment: VMAS divides the force by it and scales friction and PID by it
    robot.linear_friction = friction
    controller = robot.controller
    if getattr(controller, "use_integrator", False) and controller.integrator_windup_cutoff is not None:
        controller.integrator_windup_cutoff = controller.integrator_windup_cutoff * cutoff_scale
    controller.reset()
    robot.set_pos(torch.tensor([0.0, far]).expand(k, 2).clone(), batch_index=None)
    robot.set_vel(start_vel.clone(), batch_index=None)
    for other in team.agents[1:]:
        other.set_pos(torch.tensor([0.0, -far]).expand(k, 2).clone(), batch_index=None)
        other.set_vel(torch.zeros(k, 2), batch_index=None)
