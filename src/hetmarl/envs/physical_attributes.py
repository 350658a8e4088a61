"""What a team's agents are physically: body, actuators and sensors as the simulator has them.

The taxonomy's physical axis compares agents by these values, and calibration starts from the
robot's. They are read from VMAS's agent objects, so this module sits with ``team_env``.
"""

from __future__ import annotations

import torch

from hetmarl.envs.team_env import TeamEnv


def physical_attributes(team: TeamEnv) -> list[dict[str, object]]:
    """One dict of plain values per agent: its body, actuators and sensors as the simulator has them.

    Read after a reset: some scenarios draw physical properties on every reset (het_mass draws
    both masses once per reset, for the whole batch), so what this returns is the current draw.
    ``name`` is a label, not an attribute. Drag and friction left to the world's default are
    reported as the world's value, since that is what acts on the agent. Per-action-dimension
    values (``u_range``, ...) are one number when equal over the dimensions, else a list.
    """
    from vmas.simulator.core import Box, Line, Sphere

    world = team.env.world
    found: list[dict[str, object]] = []
    for i, agent in enumerate(team.agents):
        shape = agent.shape
        if isinstance(shape, Sphere):
            size = {"radius": shape.radius}
        elif isinstance(shape, Box):
            size = {"length": shape.length, "width": shape.width}
        elif isinstance(shape, Line):
            size = {"length": shape.length}  # its width is a rendering constant
        else:
            size = {}
        controller = getattr(agent, "controller", None)  # a scenario's, e.g. give_way's PID
        attrs = {
            "name": agent.name,
            "mass": agent.mass,
            "shape": type(shape).__name__,
            **size,
            "u_range": agent.u_range,
            "u_multiplier": agent.u_multiplier,
            "u_noise": agent.u_noise,
            "f_range": agent.f_range,
            "max_f": agent.max_f,
            "t_range": agent.t_range,
            "max_t": agent.max_t,
            "max_speed": agent.max_speed,
            "v_range": agent.v_range,
            "drag": world._drag if agent.drag is None else agent.drag,
            "linear_friction": world._linear_friction if agent.linear_friction is None else agent.linear_friction,
            "angular_friction": world._angular_friction if agent.angular_friction is None else agent.angular_friction,
            "gravity": agent.gravity,
            "dynamics": type(agent.dynamics).__name__,
            "controller": None if controller is None else _describe_controller(controller),
            "movable": agent.movable,
            "rotatable": agent.rotatable,
            "collide": agent.collide,
            "silent": agent.silent,
            "obs_range": agent._obs_range,
            "sensors": [_describe_sensor(s) for s in agent.sensors],
        }
        plain = {key: _plain(value) for key, value in attrs.items()}
        found.append({**plain, "obs_size": team.obs_sizes[i], "action_size": team.act_sizes[i]})
    return found


def _plain(value):
    """A simulator value as plain Python (for JSON and for comparing agents).

    Tensors and sequences whose entries are all equal become that one entry, so ``u_range=1``
    and ``u_range=[1, 1]`` compare equal; numbers become floats (``mass=1`` and ``mass=1.0`` are
    one mass) with 6 significant digits, which hides float32 noise (0.1 read back as
    0.10000000149) and nothing that is physically different.
    """
    if isinstance(value, torch.Tensor):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        items = [_plain(v) for v in value]
        return items[0] if items and all(v == items[0] for v in items) else items
    if value is None or isinstance(value, (bool, str)):
        return value
    return float(f"{float(value):.6g}")


def _describe_controller(controller) -> str:
    # VMAS's VelocityController keeps its PID terms under these names.
    terms = {k: getattr(controller, k) for k in ("ctrl_gain", "integralTs", "derivativeTs") if hasattr(controller, k)}
    return f"{type(controller).__name__}({', '.join(f'{k}={_plain(v)}' for k, v in terms.items())})"


def _describe_sensor(sensor) -> str:
    angles, max_range = getattr(sensor, "_angles", None), getattr(sensor, "_max_range", None)
    if angles is None or max_range is None:
        return type(sensor).__name__
    return f"{type(sensor).__name__}(rays={angles.shape[-1]}, range={_plain(max_range)})"
