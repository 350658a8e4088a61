"""hetmarl's own scenarios: give_way as Fig. 4 ran it, joint_passage_size as Fig. 6 ran it, and the
scripted give-way that stands in for an optimal team."""

import csv
import dataclasses
import math

import pytest
import torch

from hetmarl.cli import main
from hetmarl.envs import TeamEnv, check_scenario
from hetmarl.envs.scenarios import GiveWay, JointPassageSize
from hetmarl.envs.scripted import scripted_give_way
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import play
from hetmarl.presets import resolve_config
from hetmarl.training import train
from hetmarl.training.trainer import episode_mean

PLAIN_JOINT_PASSAGE = [
    "env.kwargs.collision_reward=0",
    "env.kwargs.use_vel_controller=false",
    "env.kwargs.u_range=1",
    "env.kwargs.wall_collision_all_agents=false",
]


def env_for(name, overrides=(), num_envs=2):
    cfg = resolve_config(name, overrides=list(overrides))
    return TeamEnv(dataclasses.replace(cfg.env, obs_noise=0.0), num_envs=num_envs, seed=0)


def distances(env):
    return torch.stack([(a.state.pos - a.goal.state.pos).norm(dim=-1) for a in env.agents], dim=-1)


# ---------------------------------------------------------------------- give_way_paper
def test_give_way_paper_runs_the_paper_era_robots_and_leaves_give_way_alone():
    paper, plain = env_for("give_way_paper"), env_for("give_way")
    for env, dt, mass, radius, speed in ((paper, 0.1, 2.0, 0.175, 1.0), (plain, 0.05, 1.0, 0.16, 0.5)):
        assert [a.mass for a in env.agents] == [mass, mass]
        assert [a.shape.radius for a in env.agents] == [radius, radius]
        assert [a.goal.shape.radius for a in env.agents] == [radius / 2, radius / 2]
        assert torch.all(env.u_range == speed)
        env.seed(0)
        env.reset()
        full = torch.zeros(env.num_envs, 2, 2)
        full[:, 0, 0] = 1.0  # agent 0 drives along the empty half of the corridor
        for _ in range(int(2.0 / dt)):  # two seconds of simulated time
            before = env.agents[0].state.pos[:, 0].clone()
            env.step(full)
        vel = env.agents[0].state.vel[:, 0]
        # Close to its top speed (the paper-era drag holds it a little below), and a step moves it
        # by speed x dt: the integrator uses dt.
        assert ((vel > 0.85 * speed) & (vel <= speed + 1e-4)).all(), vel
        assert torch.allclose(env.agents[0].state.pos[:, 0] - before, vel * dt, rtol=0.05)


@pytest.mark.parametrize("yielder", [0, 1])
def test_scripted_give_way_on_give_way_paper_earns_the_papers_700_per_agent_and_terminates_on_success(yielder):
    env = env_for("give_way_paper", num_envs=2)
    model = scripted_give_way(env, yielder=yielder)
    env.seed(0)
    obs = env.reset()
    start = distances(env)
    returns, length = torch.zeros(2, 2), None
    for t in range(env.cfg.max_steps):
        obs, reward, terminated, success, extras = env.step(model(obs)[0])
        returns += reward
        assert torch.equal(terminated, success)  # it ends exactly when both are on their goals
        if terminated.all():
            length = t + 1
            break
        assert extras["final_rew"].eq(0).all()
    assert length is not None and length < 150, "the scripted crossing takes about 100 of the 200 steps"
    assert extras["final_rew"].eq(200).all()  # the bonus, paid once, on the last step
    # The reward is shared, so each agent's return is the team's; the paper's curve (VMAS's RLlib
    # wrapper averages the agents' rewards) plots this per-agent figure. Shaping telescopes:
    # 100 x (both robots' distance covered) + 200 = about 1045, well above the paper's 700.
    torch.testing.assert_close(returns[:, 0], returns[:, 1])
    expected = 100 * (start - distances(env)).sum(-1) + 200
    torch.testing.assert_close(returns[:, 0], expected, rtol=1e-4, atol=1e-2)
    assert (returns[:, 0] > 1000).all()


def test_scripted_give_way_also_succeeds_when_its_actions_are_sampled():
    cfg = dataclasses.replace(resolve_config("give_way_paper").env, obs_noise=0.0)
    stats = play(cfg, scripted_give_way, episodes=1, deterministic=False)
    assert stats.success.all() and (stats.returns > 1000).all()


def test_scripted_give_way_succeeds_on_vmas_give_way():
    cfg = dataclasses.replace(resolve_config("give_way").env, obs_noise=0.0)
    stats = play(cfg, scripted_give_way, episodes=1)
    assert stats.success.all()
    # Per agent: about 8.57 of shaping plus final_reward 0.005 for each of the ~220 steps left
    # once both are on their goals (the notes' 10.25 is with VMAS's default final_reward 0.01).
    per_agent = stats.returns.mean(-1)
    assert ((per_agent > 9.3) & (per_agent < 9.9)).all(), per_agent


def test_scripted_give_way_refuses_other_scenarios():
    with pytest.raises(HetmarlError, match="give_way"):
        scripted_give_way(env_for("het_mass"))


# ---------------------------------------------------------------------- registry and checks
def test_hetmarl_scenarios_take_their_own_kwargs_and_those_of_the_vmas_scenario_they_extend():
    check_scenario("give_way_paper", {"dt": 0.1, "agent_mass": 2.0, "v_range": 1.0, "pos_shaping_factor": 100})
    check_scenario("joint_passage_size", {"u_range": 0.5, "wall_collision_all_agents": True, "collision_reward": -0.1})
    with pytest.raises(HetmarlError, match="v_range"):
        check_scenario("give_way_paper", {"u_range": 1.0})  # give_way's speed is v_range
    with pytest.raises(HetmarlError, match="n_agents"):
        check_scenario("give_way_paper", {"n_agents": 3})  # only an example in BaseScenario's docstring
    with pytest.raises(HetmarlError, match="give_way_paper"):
        check_scenario("give_way_papr", {})


def test_scenarios_command_lists_the_paper_variants_and_their_departures(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "give_way_paper" in out and "done_on_completion=True" in out and "reward > 700" in out
    assert "wall_collision_all_agents=True" in out and "plain VMAS 1.5.2" in out


# ---------------------------------------------------------------------- joint_passage_size
def place(env, p0, p1):
    """Put the two robots (and the rod between them) at p0, p1 in every environment."""
    sc = env.env.scenario
    d = p1 - p0
    for e in range(env.num_envs):
        env.agents[0].set_pos(p0, batch_index=e)
        env.agents[1].set_pos(p1, batch_index=e)
        sc.joint.landmark.set_pos((p0 + p1) / 2, batch_index=e)
        sc.joint.landmark.set_rot(torch.atan2(d[1:], d[:1]), batch_index=e)


@pytest.mark.parametrize("overrides, penalised", [([], (True, True)), (PLAIN_JOINT_PASSAGE[3:], (False, True))])
def test_each_robot_is_penalised_for_its_own_wall_contact(overrides, penalised):
    # wall_collision_all_agents (the default) counts each robot's contacts; VMAS 1.5.2 only the last robot's.
    for who in (0, 1):
        env = env_for("joint_passage_size", overrides)
        env.reset()
        sc = env.env.scenario
        wall_x = sc.world.x_semidim + sc.agent_radius  # the right-hand outer wall
        radius = env.agents[who].shape.radius
        touching = torch.tensor([wall_x - radius, -0.6])
        other = touching - torch.tensor([sc.joint_length, 0.0])
        place(env, *((touching, other) if who == 0 else (other, touching)))
        push = torch.zeros(env.num_envs, 2, 2)
        push[:, who, 0] = 1.0  # keep it pressed against the wall
        for _ in range(2):
            _, reward, _, _, extras = env.step(push)
            expected = -0.1 if penalised[who] else 0.0
            torch.testing.assert_close(extras["collision_rew"], torch.full((env.num_envs,), expected))
            torch.testing.assert_close(reward[:, 0], reward[:, 1])  # one team reward


@pytest.mark.parametrize("overrides, desired", [([], 0.5), (PLAIN_JOINT_PASSAGE, 1.0)])
def test_joint_passage_size_commands_reach_the_robots_scaled_by_their_range(overrides, desired):
    env = env_for("joint_passage_size", overrides)
    assert torch.all(env.u_range == desired) and all(a.u_range == desired for a in env.agents)
    assert all(float(space.high.max()) == desired for space in env.env.action_space)
    sc = env.env.scenario
    seen = []
    process_action = sc.process_action

    def spy(agent):  # what VMAS hands the scenario: the command after TeamEnv's scaling and clamping
        seen.append(agent.action.u.clone())
        process_action(agent)

    sc.process_action = spy
    env.reset()
    action = torch.tensor([1.0, -3.0]).expand(env.num_envs, 2, 2)  # full range, and far beyond it
    env.step(action)
    for u in seen:
        torch.testing.assert_close(u, torch.tensor([desired, -desired]).expand_as(u))
    assert len(seen) == 2


@pytest.mark.parametrize("horizontal, expected", [(True, 1.0), (False, 0.0)])
def test_crossing_rot_reports_the_rods_orientation_on_the_step_it_crosses(horizontal, expected):
    env = env_for("joint_passage_size", num_envs=1)
    env.reset()
    sc = env.env.scenario
    angle = float(sc.middle_angle[0]) if horizontal else math.pi / 2  # the orientation the gaps ask for
    centre, half = torch.tensor([0.0, 0.55]), sc.joint_length / 2 * torch.tensor([math.cos(angle), math.sin(angle)])
    place(env, centre - half, centre + half)  # above the gaps, rod pointing from agent 0 to agent 1
    _, _, _, success, extras = env.step(torch.zeros(1, 2, 2))
    assert success.all()  # both robots are past the gaps: the rod has crossed, on this step
    torch.testing.assert_close(extras["crossing_rot"], torch.tensor([expected]), atol=0.02, rtol=0)
    _, _, _, success, extras = env.step(torch.zeros(1, 2, 2))
    assert not success.any() and extras["crossing_rot"].eq(0).all()  # reported once per episode


def test_crossing_rot_averages_only_over_episodes_that_crossed():
    values = torch.tensor([0.9, 0.0, 0.5])
    assert episode_mean(values, torch.tensor([True, False, True]), True) == pytest.approx(0.7)
    assert math.isnan(episode_mean(values, torch.tensor([False, False, False]), True))
    assert episode_mean(values, None, False) == pytest.approx(1.4 / 3)


def test_a_short_joint_passage_size_training_logs_crossing_rot(tmp_path):
    tiny = ["env.max_steps=20", "ppo.batch_size=40", "ppo.minibatch_size=20", "ppo.epochs=1", "train.iterations=1"]
    cfg = resolve_config("joint_passage_size", "fast", overrides=[*tiny, "train.update_threads=1"])
    train(cfg, out=tmp_path / "run", tensorboard=False, progress=False)
    with open(tmp_path / "run" / "metrics.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert "rollout/crossing_rot" in row and "rollout/rot_rew" in row
    # Empty (NaN) when no environment crossed in the iteration, else an orientation in [-1, 1].
    assert row["rollout/crossing_rot"] == "" or -1.0 <= float(row["rollout/crossing_rot"]) <= 1.0


@pytest.mark.parametrize("name, cls", [("give_way", GiveWay), ("joint_passage_size", JointPassageSize)])
def test_hetmarl_scenario_classes_without_their_kwargs_are_vmas_exactly(name, cls):
    import vmas  # the reference: VMAS's own scenario of that name

    def rollout(scenario):
        env = vmas.make_env(scenario, num_envs=3, seed=7, continuous_actions=True)
        gen = torch.Generator().manual_seed(7)
        out = []
        for _ in range(20):
            actions = [torch.rand(3, 2, generator=gen) * 2 - 1 for _ in env.agents]
            obs, rews, _, _ = env.step([a * agent.u_range for a, agent in zip(actions, env.agents)])
            out += [*obs, *rews]
        return torch.cat([x.reshape(-1) for x in out])

    torch.testing.assert_close(rollout(cls()), rollout(name), rtol=0, atol=0)
