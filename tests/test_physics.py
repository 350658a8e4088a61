"""The exact physics speed-ups (envs/physics.py) leave every trajectory bit for bit unchanged."""

import pytest
import torch

from hetmarl.envs import SCENARIOS, TeamEnv
from hetmarl.presets import resolve_config


def entity_states(env: TeamEnv) -> list[torch.Tensor]:
    """Every entity's position, velocity, rotation and angular velocity in the simulator."""
    return [getattr(e.state, k).clone() for e in env.env.world.entities for k in ("pos", "vel", "rot", "ang_vel")]


def play(env: TeamEnv, steps: int, seed: int) -> list[torch.Tensor]:
    """Random actions for ``steps`` steps, resetting finished envs and env 0 every 25 steps; all
    that the trainer reads, and the simulator's state after each step."""
    actions = torch.Generator().manual_seed(seed)
    env.seed(seed)
    out = [env.reset()]
    for t in range(steps):
        action = torch.rand(env.num_envs, env.n_agents, env.act_dim, generator=actions) * 2 - 1
        torch.manual_seed(seed + t)  # VMAS draws from the process's RNG: give both runs the same
        obs, reward, terminated, success, _ = env.step(action)
        out += [obs, reward, terminated, *entity_states(env)]
        if success is not None:
            out.append(success)
        done = [i for i in range(env.num_envs) if terminated[i] or (i == 0 and t % 25 == 24)]
        if done:
            torch.manual_seed(seed - t)
            out.append(env.reset_many(done))
    return out


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_speedups_give_the_unmodified_simulators_trajectory_bit_for_bit(name):
    cfg = resolve_config(name).env
    fast = play(TeamEnv(cfg, num_envs=4, seed=1, exact_speedups=True), steps=60, seed=7)
    plain = play(TeamEnv(cfg, num_envs=4, seed=1, exact_speedups=False), steps=60, seed=7)
    assert len(fast) == len(plain)
    for a, b in zip(fast, plain):
        assert torch.equal(a, b)


def test_the_trajectory_check_sees_a_change_in_the_physics():
    """The comparison above would fail for a world whose friction really differs."""
    cfg = resolve_config("give_way").env
    changed = TeamEnv(cfg, num_envs=4, seed=1, exact_speedups=False)
    for agent in changed.env.world.agents:
        agent.linear_friction = 0.2  # the scenario's is 0.1
    plain = TeamEnv(cfg, num_envs=4, seed=1, exact_speedups=False)
    assert any(not torch.equal(a, b) for a, b in zip(play(changed, 30, seed=7), play(plain, 30, seed=7)))


def test_friction_is_skipped_for_fixed_entities_only():
    from vmas.simulator.core import World

    computed = []
    original = World._apply_friction_force
    World._apply_friction_force = lambda self, entity: computed.append(entity)  # records, computes nothing
    try:
        world = TeamEnv(resolve_config("give_way").env, num_envs=2).env.world  # wraps the recording method
        world.step()
    finally:
        World._apply_friction_force = original
    fixed = [e for e in world.entities if not (e.movable or e.rotatable)]
    assert fixed, "give_way has walls and goal markers"
    assert all(e.movable or e.rotatable for e in computed)
    assert {e.name for e in computed} == {a.name for a in world.agents}


def test_the_simulator_class_is_left_unchanged():
    from vmas.simulator.core import World

    before = World._apply_friction_force
    TeamEnv(resolve_config("give_way").env, num_envs=2)
    assert World._apply_friction_force is before
    assert "_apply_friction_force" not in vars(TeamEnv(resolve_config("give_way").env, num_envs=2, exact_speedups=False).env.world)


@pytest.mark.parametrize("name", ["joint_passage", "joint_passage_size"])
def test_passage_rewards_with_and_without_a_contact_cost_match_the_unmodified_simulator(name):
    for cost in (0.0, -0.1):
        cfg = resolve_config(name, overrides=[f"env.kwargs.collision_reward={cost}"]).env
        fast = play(TeamEnv(cfg, num_envs=4, seed=1, exact_speedups=True), steps=40, seed=3)
        plain = play(TeamEnv(cfg, num_envs=4, seed=1, exact_speedups=False), steps=40, seed=3)
        assert all(torch.equal(a, b) for a, b in zip(fast, plain, strict=True))


def contact_distances_per_step(name: str, cost: float) -> int:
    """How many times one step's reward asks the world for a distance."""
    env = TeamEnv(resolve_config(name, overrides=[f"env.kwargs.collision_reward={cost}"]).env, num_envs=2)
    world, asked = env.env.world, []
    measure = type(world).get_distance

    def counted(self, *args, **kwargs):
        asked.append(1)
        return measure(self, *args, **kwargs)

    type(world).get_distance = counted  # the class's method: what the reward calls when it is not skipped
    try:
        env.reset()
        env.step(torch.zeros(2, env.n_agents, env.act_dim))
    finally:
        type(world).get_distance = measure
    assert "get_distance" not in vars(world), "the skip is undone after each reward"
    return len(asked)


def test_joint_passage_asks_for_no_contact_distance_when_contacts_cost_nothing():
    assert contact_distances_per_step("joint_passage", 0.0) == 0
    assert contact_distances_per_step("joint_passage", -0.1) > 20  # robots and package against 20 boxes
