"""Scripted policies that stand in for a trained model.

A scripted policy is an ``nn.Module`` with a model's interface: ``forward(obs [..., A, obs_dim])``
returns ``(mean [..., A, act_dim], log_std [..., A, act_dim], value [..., A])``, the mean in the
policy's normalised action units ([-1, 1]; ``TeamEnv`` scales by each agent's ``u_range``). It
reads only the absolute positions in the observation, so it runs under ``hetmarl.evaluate.play``
(mean or sampled actions, observation noise) exactly as a checkpoint does:

    from hetmarl.evaluate import play
    stats = play(env_cfg, scripted_give_way, episodes=100)
"""

from __future__ import annotations

import torch

from hetmarl.errors import HetmarlError


class ScriptedGiveWay(torch.nn.Module):
    """give_way solved by hand: one robot waits in a recess while the other drives through.

    The yielder drives along the corridor to the recess, into it, and stays there until the other
    robot is past the recess; then it comes back down and drives to its goal. The other robot
    drives to a waiting point just before the recess until the yielder is inside, then to its goal.
    Every decision is taken from the current positions alone (no memory), so the script is
    unaffected by resets of single environments.

    Each robot commands a desired velocity toward its target (give_way's actions are desired
    velocities for a PID controller) with the speed ``min(v_max, gain * d, sqrt(accel * d))`` at
    distance ``d``: the square-root term plans to brake at half the force-limited deceleration
    ``accel``, which leaves room for the controller's lag (the heavy paper-era robots overshoot
    their targets otherwise).

    Args (all static geometry, in metres, world frame):
        goals: ``[2, 2]`` each robot's goal.
        recess_x: x of the recess's centre line; recess_back: y of the recess's back wall (its
            sign says on which side of the corridor the recess opens).
        recess_half_width: half the recess's opening along x.
        agent_radius, v_max: the robots' radius and top speed.
        accel: the robots' force-limited deceleration, ``f_range / mass`` (m/s^2).
        u_range: ``[2, act_dim]`` the action scale ``TeamEnv`` multiplies by.
        pos_slice: where the absolute position sits in an observation.
        yielder: index of the robot that gives way.
        gain: proportional gain from position error to desired velocity (1/s).
        log_std: the returned log standard deviation, small so that sampled actions are the mean.
    """

    goals: torch.Tensor  # buffers, declared for the type checker
    u_range: torch.Tensor

    def __init__(
        self,
        goals: torch.Tensor,
        recess_x: float,
        recess_back: float,
        recess_half_width: float,
        agent_radius: float,
        v_max: float,
        accel: float,
        u_range: torch.Tensor,
        pos_slice: slice = slice(0, 2),
        yielder: int = 0,
        gain: float = 6.0,
        log_std: float = -7.0,
    ):
        super().__init__()
        if yielder not in (0, 1):
            raise HetmarlError(f"yielder {yielder!r} is out of range; it must be 0 or 1")
        self.register_buffer("goals", torch.as_tensor(goals, dtype=torch.float32).clone())
        self.register_buffer("u_range", torch.as_tensor(u_range, dtype=torch.float32).clone())
        self.side = 1.0 if recess_back > 0 else -1.0  # +1: the recess opens at +y
        self.recess_x = float(recess_x)
        # The through robot, on the corridor's centre line, fits under the yielder once the
        # yielder's centre is two radii off that line; it stops a little deeper, within the recess.
        self.clear_depth = 2 * agent_radius + 0.01
        self.recess_depth = min(abs(recess_back) - agent_radius - 0.02, 2 * agent_radius + 0.04)
        # The yielder may come out once the through robot no longer overlaps it along x, and the
        # through robot waits where it does not block the recess's opening.
        self.clear = 2 * agent_radius + 0.02
        self.wait = recess_half_width + agent_radius + 0.05
        # Close enough to the opening's centre line to head in (the play it leaves between the
        # robot and the opening's sides, plus a little that the way in corrects).
        self.align = recess_half_width - agent_radius + 0.01
        self.v_max, self.accel, self.gain, self.log_std = float(v_max), float(accel), float(gain), float(log_std)
        self.pos_slice, self.yielder = pos_slice, yielder
        # The yielder heads for its goal's side: that is where the through robot comes from.
        self.toward = 1.0 if float(self.goals[yielder, 0]) > self.recess_x else -1.0

    def forward(self, obs: torch.Tensor):
        pos = obs[..., self.pos_slice]
        y, t = self.yielder, 1 - self.yielder
        p_y, p_t = pos[..., y, :], pos[..., t, :]
        depth_y = self.side * p_y[..., 1]  # how far the yielder is into the recess's side
        in_recess = depth_y > self.clear_depth
        passed = self.toward * (p_t[..., 0] - self.recess_x) < -self.clear
        aligned = (p_y[..., 0] - self.recess_x).abs() < self.align

        zero = torch.zeros_like(p_y[..., 0])

        def point(x: float, yy: float) -> torch.Tensor:
            return torch.stack([zero + x, zero + yy], dim=-1)

        corridor_mouth = point(self.recess_x, 0.0)  # on the corridor's centre line, at the recess
        deep = point(self.recess_x, self.side * self.recess_depth)
        # Going in: line up under the opening, then straight in; once on its way in it keeps
        # going (the target toward the back also corrects what is left of its x error).
        going_in = torch.where((aligned | (depth_y > 0.03)).unsqueeze(-1), deep, corridor_mouth)
        # Coming out: straight back to the corridor's centre line, then along it to the goal.
        coming_out = torch.where((depth_y > 0.05).unsqueeze(-1), corridor_mouth, self.goals[y].expand_as(p_y))
        target_y = torch.where(passed.unsqueeze(-1), coming_out, going_in)
        waiting = point(self.recess_x + self.toward * self.wait, 0.0)
        go_t = (in_recess | passed).unsqueeze(-1)
        target_t = torch.where(go_t, self.goals[t].expand_as(p_t), waiting)

        targets = torch.stack([target_y, target_t] if y == 0 else [target_t, target_y], dim=-2)
        error = targets - pos
        distance = error.norm(dim=-1, keepdim=True)
        speed = torch.minimum(self.gain * distance, (self.accel * distance).sqrt()).clamp(max=self.v_max)
        velocity = error / distance.clamp_min(1e-9) * speed
        mean = (velocity / self.u_range).clamp(-1.0, 1.0)
        return mean, torch.full_like(mean, self.log_std), torch.zeros(mean.shape[:-1], dtype=mean.dtype, device=mean.device)


def scripted_give_way(env, yielder: int = 0, gain: float = 6.0) -> ScriptedGiveWay:
    """The scripted give-way for a ``TeamEnv`` of ``give_way`` or ``give_way_paper``.

    Reads the static geometry (goals, the upper recess, radius, top speed) from the env's VMAS
    scenario at construction; the returned module then needs only observations.
    """
    sc = env.env.scenario
    # VMAS loads a scenario named by a string from its file, as a module of its own, so an
    # isinstance check against ``vmas.scenarios.give_way`` fails: look for give_way's map instead.
    if not all(hasattr(sc, a) for a in ("passage_1", "agent_radius", "v_range", "use_velocity_controller")):
        raise HetmarlError(f"the scripted give-way needs give_way or give_way_paper, not {env.cfg.scenario}")
    if not sc.use_velocity_controller:
        raise HetmarlError("the scripted give-way commands velocities; it needs use_velocity_controller=True")
    goals = torch.stack([a.goal.state.pos[0] for a in env.agents]).cpu()
    walls = [landmark.state.pos[0].cpu() for landmark in sc.passage_1]  # two side walls, then the back
    return ScriptedGiveWay(
        goals=goals,
        recess_x=float(walls[2][0]),
        recess_back=float(walls[2][1]),
        recess_half_width=abs(float(walls[1][0] - walls[0][0])) / 2,
        agent_radius=sc.agent_radius,
        v_max=sc.v_range,
        accel=min(a.f_range / a.mass for a in env.agents),
        u_range=env.u_range.cpu(),
        pos_slice=env.pos_slice,
        yielder=yielder,
        gain=gain,
    ).to(env.device)
