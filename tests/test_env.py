"""The VMAS adapter: layout, noise in one place, success per environment."""

import pytest
import torch

from hetmarl.envs import SCENARIOS, TeamEnv
from hetmarl.presets import resolve_config


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_paper_scenarios_build_with_declared_layout(name):
    env = TeamEnv(resolve_config(name).env, num_envs=2)
    obs = env.reset()
    assert obs.shape == (2, env.n_agents, env.obs_dim)
    raw = env.env.reset()
    # The declared slices really are the agents' absolute position and velocity.
    for i, agent in enumerate(env.agents):
        torch.testing.assert_close(raw[i][:, env.pos_slice], agent.state.pos)
        torch.testing.assert_close(raw[i][:, env.vel_slice], agent.state.vel)


def test_observation_noise_is_uniform_and_bounded():
    clean = TeamEnv(resolve_config("het_mass", overrides=["env.obs_noise=0"]).env, num_envs=64, seed=3)
    noisy = TeamEnv(resolve_config("het_mass", overrides=["env.obs_noise=0.3"]).env, num_envs=64, seed=3)
    clean.seed(3)  # VMAS keeps one RNG for the process: seed right before each reset
    clean_obs = clean.reset()
    noisy.seed(3)
    diff = noisy.reset() - clean_obs
    assert diff.abs().max() <= 0.3 + 1e-6
    assert diff.abs().max() > 0.25  # really spread over the range
    assert abs(diff.mean()) < 0.03
    # Positions (the edge features) carry the noise too, as a robot's sensors would.
    assert noisy.positions(diff).abs().max() > 0.2


def test_give_way_keeps_a_position_copy_with_its_own_noise():
    clean = TeamEnv(resolve_config("give_way", overrides=["env.obs_noise=0"]).env, num_envs=8, seed=2)
    assert clean.pos_node_feature and clean.obs_dim == clean.sim_obs_dim + 2
    clean.seed(2)
    obs = clean.reset()
    torch.testing.assert_close(obs[..., -2:], clean.positions(obs))  # the copy is the position
    noisy = TeamEnv(resolve_config("give_way", overrides=["env.obs_noise=0.2"]).env, num_envs=8, seed=2)
    noisy.seed(2)
    noise = noisy.reset() - obs
    # Each copy gets its own draw: the edge position and the node position disagree.
    assert not torch.allclose(noise[..., -2:], noisy.positions(noise))
    assert noise[..., -2:].abs().max() <= 0.2 + 1e-6


def test_position_copy_is_off_outside_give_way_and_can_be_switched():
    assert not TeamEnv(resolve_config("het_mass").env, num_envs=2).pos_node_feature
    env = TeamEnv(resolve_config("give_way", overrides=["env.pos_node_feature=false"]).env, num_envs=2)
    assert not env.pos_node_feature and env.obs_dim == env.sim_obs_dim


def test_give_way_penalises_robot_collisions_from_the_start():
    env = TeamEnv(resolve_config("give_way").env, num_envs=2)
    assert env.scenario_param("agent_collision_penalty") == -0.1


def test_actions_are_scaled_and_clamped_to_the_agent_range():
    env = TeamEnv(resolve_config("give_way").env, num_envs=2)
    assert torch.allclose(env.u_range, torch.full_like(env.u_range, 0.5))  # give_way v_range
    env.reset()
    env.step(torch.full((2, 2, 2), 5.0))  # far out of range: clamped, not an error


def test_give_way_success_is_per_environment():
    env = TeamEnv(resolve_config("give_way").env, num_envs=3)
    env.reset()
    # Put both agents of env 1 on their goals: only env 1 succeeds.
    for agent in env.agents:
        agent.set_pos(agent.goal.state.pos[1:2].clone(), batch_index=1)
    _, _, terminated, success, extras = env.step(torch.zeros(3, 2, 2))
    assert success.tolist() == [False, True, False]
    assert set(extras) >= {"pos_rew"}
    assert not terminated.any()


def test_joint_passage_success_signal_exists():
    env = TeamEnv(resolve_config("joint_passage_size").env, num_envs=2)
    env.reset()
    _, _, terminated, success, _ = env.step(torch.zeros(2, 2, env.act_dim))
    assert success.shape == (2,) and success.dtype == torch.bool and not success.any()
    assert not terminated.any()


def test_scenario_params_for_curricula():
    env = TeamEnv(resolve_config("give_way").env, num_envs=2)
    env.set_scenario_param("passage_collision_penalty", -0.1)
    assert env.scenario_param("passage_collision_penalty") == -0.1


def test_terminated_envs_restart_and_their_episodes_are_counted():
    from hetmarl.models import build_model
    from hetmarl.ppo import collect

    cfg = resolve_config("give_way", overrides=["env.kwargs.done_on_completion=true", "env.max_steps=30"])
    env = TeamEnv(cfg.env, num_envs=3)

    class Teleport(torch.nn.Module):
        """Puts env 0's agents on their goals at step 5 (a termination), then acts like a still policy."""

        def __init__(self):
            super().__init__()
            self.calls = 0

        def forward(self, obs):
            self.calls += 1
            if self.calls == 5:
                for agent in env.agents:
                    agent.set_pos(agent.goal.state.pos[0:1].clone(), batch_index=0)
            zeros = torch.zeros(*obs.shape[:-1], env.act_dim)
            return zeros, zeros, torch.zeros(obs.shape[:-1])

    build_model(cfg.model, env)  # the env is a valid training env
    rollout, stats = collect(env, Teleport(), 30, None, deterministic=True)
    assert rollout.terminated[:, 0].sum() == 1 and not rollout.terminated[:, 1:].any()
    assert rollout.episode_end[-1].all()
    # env 0: one finished (successful) episode, its restarted one is cut by the rollout end;
    # envs 1 and 2 each one full-length episode.
    assert len(stats.returns) == 3
    assert stats.success.sum() == 1
