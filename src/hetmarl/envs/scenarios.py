"""hetmarl's own scenarios: VMAS 1.5.2 scenarios with the knobs the paper's runs need.

Each class subclasses the VMAS scenario it changes and adds keyword arguments whose defaults
leave VMAS 1.5.2's behaviour exactly as it is; the paper's values live in the registry
(``ScenarioSpec.factory`` names the class, ``ScenarioSpec.kwargs`` sets the values), so a run's
``config.yaml`` records every departure. The facts behind each knob are in the registry and the
README's Scenarios table.

Some settings have no kwarg and no public setter in VMAS 1.5.2 (the world's time step, an
entity's shape, an action's range). They are set on the private attributes VMAS reads them from,
in ``make_world``, before the environment derives its action spaces from them; the tests check
that the simulation really uses the new values.
"""

from __future__ import annotations

import math

import torch
from vmas.scenarios.give_way import Scenario as VmasGiveWay
from vmas.scenarios.joint_passage_size import Scenario as VmasJointPassageSize
from vmas.scenarios.navigation import Scenario as VmasNavigation
from vmas.simulator.controllers.velocity_controller import VelocityController
from vmas.simulator.core import Sphere


class GiveWay(VmasGiveWay):
    """VMAS 1.5.2's give_way with the physics of the paper-era (VMAS ``aamas``) one as kwargs.

    Extra kwargs (None keeps VMAS 1.5.2's value):

    - ``dt``: simulation time step (1.5.2: 0.05).
    - ``drag``: the fraction of every robot's velocity the world removes each step (1.5.2: 0).
    - ``agent_mass``: mass of both robots (1.5.2: 1).
    - ``agent_radius``: radius of both (spherical) robots; the goals keep half of it, and the
      goals' distance from the end walls follows it, as in 1.5.2 (1.5.2: 0.16).
    - ``controller_params``: the velocity controller's standard-form PID parameters
      ``[gain, integral time, derivative time]`` (1.5.2: ``[2, 6, 0.002]``).
    """

    def make_world(self, batch_dim: int, device: torch.device, **kwargs):
        dt = kwargs.pop("dt", None)
        drag = kwargs.pop("drag", None)
        agent_mass = kwargs.pop("agent_mass", None)
        self._radius_override = kwargs.pop("agent_radius", None)
        controller_params = kwargs.pop("controller_params", None)
        world = super().make_world(batch_dim, device, **kwargs)
        if dt is not None:
            # World.dt has no setter; the integrator reads both of these.
            world._dt = float(dt)
            world._sub_dt = world._dt / world._substeps
        if drag is not None:
            world._drag = float(drag)  # no setter either
        for agent in world.agents:
            if agent_mass is not None:
                agent.mass = float(agent_mass)
            if self._radius_override is not None and isinstance(agent.shape, Sphere):
                agent._shape = Sphere(radius=self.agent_radius)  # Entity.shape has no setter
                agent.goal._shape = Sphere(radius=self.agent_radius / 2)
            if self.use_velocity_controller and (dt is not None or controller_params is not None):
                # The PID controller copies dt (and its integrator cut-off) when it is built.
                c = agent.controller
                params = controller_params or (c.ctrl_gain, c.integralTs, c.derivativeTs)
                agent.controller = VelocityController(agent, world, [float(x) for x in params], "standard")
        return world

    def spawn_map(self, world):
        # The parent builds the agents with ``self.agent_radius`` and then calls spawn_map, which
        # derives the goals' distance from the walls from it: set the radius here so the map
        # follows, and resize the already-built shapes in make_world.
        if self._radius_override is not None:
            self.agent_radius = float(self._radius_override)
        super().spawn_map(world)


class JointPassageSize(VmasJointPassageSize):
    """VMAS 1.5.2's joint_passage_size with the paper-era action range and wall penalty.

    Extra kwargs:

    - ``u_range`` (None keeps 1.5.2's 1): each robot's action range. With
      ``use_vel_controller`` it is the desired speed, as on the paper-era robots (0.5).
    - ``wall_collision_all_agents`` (False keeps 1.5.2): count every robot's contacts with the
      outer walls in the team's collision reward. In 1.5.2 the wall loop sits after the agent
      loop, so only the last robot's wall contacts are penalised; the paper-era code counted
      each robot's.

    Adds the info entry ``crossing_rot``: on the step the rod crosses (``passed``), the cosine of
    the rod's angle to the orientation the passage asks for (+1: horizontal, small robot at the
    small gap, the heterogeneous crossing; 0: vertical, one robot after the other through the big
    gap); 0 on every other step. The rod is not collidable, so ``passed`` alone cannot tell the two.
    """

    def make_world(self, batch_dim: int, device: torch.device, **kwargs):
        u_range = kwargs.pop("u_range", None)
        self.wall_collision_all_agents = bool(kwargs.pop("wall_collision_all_agents", False))
        world = super().make_world(batch_dim, device, **kwargs)
        if u_range is not None:
            for agent in world.agents:
                # Action.u_range has no setter; VMAS clamps actions to, and builds the action
                # space from, this value (and caches it as a tensor).
                agent.action._u_range = float(u_range)
                agent.action._u_range_tensor = None
        return world

    def _collision_entities(self):
        """What the parent's passage-collision loop iterates over (its wall loop sees the last)."""
        return self.world.agents + ([self.mass] if self.asym_package else [])

    def reward(self, agent):
        rew = super().reward(agent)
        if agent is self.world.agents[0] and self.wall_collision_all_agents and self.collision_reward != 0:
            extra = torch.zeros_like(self.collision_rew)
            for entity in self._collision_entities()[:-1]:  # the parent counted the last one already
                for wall in self.walls:
                    touching = self.world.get_distance(entity, wall) <= self.min_collision_distance
                    extra[touching] += self.collision_reward
            # In place: the parent returns this same tensor to the other agents, and logs it.
            self.collision_rew += extra
            self.rew += extra
        return rew

    def info(self, agent):
        info = super().info(agent)
        if agent is self.world.agents[0]:
            rot = self.joint.landmark.state.rot.squeeze(-1)
            cos = torch.cos(rot - self.middle_angle.squeeze(-1))
            # With four passages the shaping ignores the rod's direction (a 0-180 degree angle).
            orientation = cos.abs() if self.middle_angle_180 else cos
            # The parent returns the same dict to every agent: the entry reaches all of them.
            info["crossing_rot"] = orientation * info["passed"]
        return info


class Navigation(VmasNavigation):
    """VMAS 1.5.2's navigation with a spawn square that grows with the team, and a success signal.

    Extra kwarg:

    - ``spawn_density`` (None keeps 1.5.2): at most this many agents per square metre of the
      square the agents and their goals spawn in. The square's half-widths (``world_spawning_x``
      and ``_y``, 1.5.2: 1) grow to ``sqrt(n_agents / spawn_density) / 2`` where that is larger,
      and never shrink. 1.5.2's +-1 m square cannot hold 32 agents and their goals, which all
      keep 0.25 m apart: VMAS's spawner then retries forever.

    ``goal_reached``: every agent within its own radius of its goal, the condition that ends the
    episode (``done``). The scenario's ``all_goal_reached``, which pays the final reward, asks for
    the goal's smaller radius (0.05 m against the agents' 0.1 m): by then the episode has ended.
    """

    def make_world(self, batch_dim: int, device: torch.device, **kwargs):
        density = kwargs.pop("spawn_density", None)
        if density is not None:
            half = math.sqrt(kwargs.get("n_agents", 4) / float(density)) / 2
            for key in ("world_spawning_x", "world_spawning_y"):
                kwargs[key] = max(float(kwargs.get(key, 1.0)), half)
        return super().make_world(batch_dim, device, **kwargs)

    @property
    def goal_reached(self) -> torch.Tensor:
        return self.done()
