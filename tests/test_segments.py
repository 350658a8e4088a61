"""``ppo.rollout_steps`` (``training.segments``): episodes that go on across iterations, and a resume that stays exact."""

import math

import pytest
import torch

from conftest import tiny_config
from hetmarl.checkpoint import CheckpointDir, load_checkpoint
from hetmarl.config import TIME_LIMITS
from hetmarl.curriculum import Callback
from hetmarl.envs import TeamEnv
from hetmarl.envs.scripted import scripted_give_way
from hetmarl.errors import HetmarlError
from hetmarl.logger import read_metrics
from hetmarl.models import build_model
from hetmarl.ppo import Carry, collect, collect_rollout, make_batch
from hetmarl.presets import resolve_config
from hetmarl.training import Trainer, TrainingInterrupted, iteration_seed, train
from hetmarl.training.segments import SegmentCollector, staggered_start
from hetmarl.training.sizing import num_envs_for
from test_checkpoint import InterruptAt, comparable  # read_metrics gives one NaN object, so rows compare equal

HALF = ["ppo.rollout_steps=100"]  # het_mass episodes are 200 steps: segments of 2 iterations


def test_a_rollout_split_in_two_continues_the_same_episodes():
    cfg = tiny_config("het_mass", "hetgppo")
    env = TeamEnv(cfg.env, num_envs=3, device="cpu", seed=0)
    torch.manual_seed(0)
    model = build_model(cfg.model, env)
    env.seed(5)
    whole, whole_stats = collect(env, model, 200, None, deterministic=True)
    env.seed(5)
    first, first_stats, carry = collect_rollout(env, model, 100, None, True, time_limit=200, continues=True)
    second, second_stats, end = collect_rollout(env, model, 100, None, True, carry=carry, time_limit=200)
    assert end is None and len(first_stats.returns) == 0  # nothing ended at the cut
    for key in ("obs", "actions", "rewards", "values"):
        torch.testing.assert_close(torch.cat([getattr(first, key), getattr(second, key)]), getattr(whole, key), rtol=0, atol=0)
    # The cut bootstraps from the value where the second part goes on, as inside one rollout.
    torch.testing.assert_close(first.next_values[-1], second.values[0], rtol=0, atol=0)
    assert bool(first.episode_end[-1].all()) and not bool(first.terminated[-1].any() or first.at_limit.any())
    # Where the episodes reach their time limit, both rollouts mark it.
    assert bool(second.at_limit[-1].all()) and bool(whole.at_limit[-1].all())
    torch.testing.assert_close(second_stats.returns, whole_stats.returns)


@pytest.mark.parametrize("time_limit", TIME_LIMITS)
def test_the_time_limit_ends_the_return_or_bootstraps_as_ppo_time_limit_says(time_limit):
    cfg = tiny_config("het_mass", "hetgppo", [f"ppo.time_limit={time_limit}"])  # het_mass never terminates
    env = TeamEnv(cfg.env, num_envs=2, device="cpu", seed=0)
    torch.manual_seed(0)
    model = build_model(cfg.model, env)
    rollout, _ = collect(env, model, 200, torch.Generator().manual_seed(0))
    assert not bool(rollout.terminated.any()) and not bool(rollout.at_limit[:-1].any()) and bool(rollout.at_limit[-1].all())
    last_step_targets = make_batch(rollout, cfg.ppo).returns[-2:]  # the last step's two envs
    after = 0.0 if time_limit == "terminal" else cfg.ppo.gamma * rollout.next_values[-1]
    torch.testing.assert_close(last_step_targets, rollout.rewards[-1] + after)
    assert bool((rollout.next_values[-1] != 0).any())  # the two differ: the critic does not value the end at 0


@pytest.mark.parametrize("model_name, critic", [("hetgppo", "separate"), ("hetgppo", "shared"), ("mappo", "separate")])
def test_a_rollouts_values_are_the_critics_values_of_its_observations(model_name, critic):
    # A critic of its own values the whole rollout in one pass after it; a shared one at each step.
    cfg = tiny_config("het_mass", model_name, [f"model.critic={critic}"])
    env = TeamEnv(cfg.env, num_envs=3, device="cpu", seed=0)
    torch.manual_seed(0)
    model = build_model(cfg.model, env)
    assert model.value_is_separate == (critic == "separate")
    env.seed(5)
    rollout, _, carry = collect_rollout(env, model, 100, torch.Generator().manual_seed(0), time_limit=200, continues=True)
    with torch.no_grad():
        expected = model(rollout.obs)[2]
        torch.testing.assert_close(rollout.values, expected, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(rollout.next_values[:-1], expected[1:], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(rollout.next_values[-1], model(carry.obs)[2], rtol=1e-5, atol=1e-5)


def test_a_staggered_start_spreads_the_episodes_over_the_segment_and_each_env_finishes_one():
    cfg = tiny_config("het_mass", "hetgppo")
    env = TeamEnv(cfg.env, num_envs=8, device="cpu", seed=0)
    torch.manual_seed(0)
    model = build_model(cfg.model, env)
    sampler = torch.Generator().manual_seed(0)
    carry = staggered_start(env, model, 50, 4, sampler)  # het_mass: 200-step episodes, 4 rollouts of 50
    assert carry.ep_length.tolist() == [0, 50, 100, 150] * 2 and carry.ep_whole is not None and bool(carry.ep_whole.all())
    ended = []
    for j in range(4):
        _, stats, carry = collect_rollout(env, model, 50, sampler, False, carry, 200, continues=j < 3)
        ended.append(len(stats.returns))
    # Rollout j ends the episodes that were 150 - 50 j steps old; those restarted after them are cut.
    assert ended == [2, 2, 2, 2] and carry is None


def test_an_episode_restarted_in_place_is_not_counted_when_its_time_limit_cuts_it():
    cfg = tiny_config("het_mass", "hetgppo")
    env = TeamEnv(cfg.env, num_envs=2, device="cpu", seed=0)
    model = build_model(cfg.model, env)
    no = torch.zeros(2, dtype=torch.bool)
    start = Carry(env.reset(), torch.zeros(2, env.n_agents), no, torch.tensor([150, 150]), {}, torch.tensor([True, False]))
    _, stats, carry = collect_rollout(env, model, 50, None, True, start, 200, continues=True)
    assert len(stats.returns) == 1  # both reached the limit; only the whole one was an episode
    assert carry is not None and carry.ep_length.tolist() == [0, 0] and carry.ep_whole is not None and bool(carry.ep_whole.all())


def test_a_termination_in_the_warm_up_restarts_the_env_without_moving_its_time_limit():
    env = TeamEnv(resolve_config("give_way_paper").env, num_envs=4, device="cpu", seed=0)
    carry = staggered_start(env, scripted_give_way(env), 50, 4, torch.Generator().manual_seed(0))
    assert carry.ep_length.tolist() == [0, 50, 100, 150]  # the time limits stay on the rollouts' ends
    # The scripted crossing ends its episode in about 100 steps: the env that began 150 steps ago
    # finished one and is on a restarted one, which will not count where the time limit cuts it.
    assert carry.ep_whole is not None and carry.ep_whole.tolist()[0] and not carry.ep_whole.tolist()[3]


def test_shorter_rollouts_fill_the_batch_with_more_environments():
    whole, half = tiny_config(), tiny_config(extra=HALF)
    assert num_envs_for(half) == 2 * num_envs_for(whole)
    collector = Trainer(half).collector
    assert isinstance(collector, SegmentCollector) and collector.segment == 2
    assert not isinstance(Trainer(whole).collector, SegmentCollector)


@pytest.mark.parametrize("steps, words", [(120, ["ppo.rollout_steps=120", "env.max_steps=200", "100"]), (0, ["ppo.rollout_steps", ">= 1"])])
def test_rollout_steps_must_divide_the_episode_length(steps, words):
    with pytest.raises(HetmarlError) as err:
        tiny_config(extra=[f"ppo.rollout_steps={steps}"])
    assert all(w in str(err.value) for w in words) and "\n" not in str(err.value)


def test_episode_metrics_are_logged_over_the_whole_segment_where_it_ends(tmp_path):
    result = train(tiny_config(extra=[*HALF, "train.iterations=4"]), out=tmp_path / "run", tensorboard=False)
    rows = read_metrics(result.run_dir / "metrics.csv")
    rewards = [r["rollout/reward_mean"] for r in rows]
    assert math.isnan(rewards[0]) and math.isnan(rewards[2])  # inside a segment: not counted yet
    assert all(math.isfinite(x) for x in rewards[1::2])
    assert [r["rollout/episodes"] for r in rows] == [0.0, 8.0, 0.0, 8.0]  # het_mass: 8 envs, one episode each
    assert [r["time/frames"] for r in rows] == [800.0, 1600.0, 2400.0, 3200.0]


def test_checkpoints_inside_a_segment_hold_its_collections_so_far_and_at_its_end_none(tmp_path):
    train(tiny_config(extra=[*HALF, "train.iterations=5", "train.checkpoint_every=1", "train.keep_checkpoints=5"]), out=tmp_path / "run")
    states = {s["iteration"]: s for s in map(load_checkpoint, (tmp_path / "run" / "checkpoints").glob("iter_*.pt"))}
    assert sorted(states) == [1, 2, 3, 4, 5]  # every iteration is a resume point
    # Segments of 2 iterations: after iteration 1 or 3 one collection is in progress, after 2 or 4 none.
    assert [len(states[i]["collector"]["since_reset"]) for i in sorted(states)] == [1, 0, 1, 0, 1]
    record = states[3]["collector"]["since_reset"][0]
    assert record["seed"] == iteration_seed(0, 2)  # iteration 3 collected from a staggered start
    assert record["weights"].keys() == states[3]["model"].keys()


def test_interrupt_inside_a_segment_saves_the_last_iteration_and_resume_replays_the_segment_exactly(tmp_path):
    cfg = [*HALF, "train.iterations=4", "train.checkpoint_every=10"]
    full = train(tiny_config(extra=cfg), out=tmp_path / "full", tensorboard=False)
    with pytest.raises(TrainingInterrupted) as stop:
        train(tiny_config(extra=cfg), out=tmp_path / "cut", tensorboard=False, callbacks=[InterruptAt(3)])
    assert stop.value.iteration == 3  # iteration 3 is inside the second segment, and is kept
    assert load_checkpoint(CheckpointDir(tmp_path / "cut", 3).latest())["iteration"] == 3
    train(resume=tmp_path / "cut", tensorboard=False)
    assert comparable(read_metrics(full.run_dir / "metrics.csv")) == comparable(read_metrics(tmp_path / "cut" / "metrics.csv"))
    a = load_checkpoint(CheckpointDir(full.run_dir, 3).latest())["model"]
    b = load_checkpoint(CheckpointDir(tmp_path / "cut", 3).latest())["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


class HeavyGreenFrom(Callback):
    """A curriculum of one step: from ``iteration`` on, het_mass's green agent is ten times heavier."""

    def __init__(self, iteration):
        self.iteration = iteration

    def on_iteration_start(self, trainer, iteration):
        if iteration == self.iteration:
            trainer.env.set_scenario_param("green_mass", 40.0)


def test_a_resume_inside_a_segment_replays_the_scenario_parameters_set_in_it(tmp_path):
    # The parameter is set where the second segment starts (iteration index 2) and the run stops
    # after iteration 3, inside that segment: the resume must replay iteration 3's collection
    # with the heavier agent, as the callback will not set it again.
    cfg = [*HALF, "train.iterations=4", "train.checkpoint_every=10"]
    full = train(tiny_config(extra=cfg), out=tmp_path / "full", tensorboard=False, callbacks=[HeavyGreenFrom(2)])
    with pytest.raises(TrainingInterrupted):
        train(tiny_config(extra=cfg), out=tmp_path / "cut", tensorboard=False, callbacks=[HeavyGreenFrom(2), InterruptAt(3)])
    train(resume=tmp_path / "cut", tensorboard=False, callbacks=[HeavyGreenFrom(2)])
    rows = comparable(read_metrics(full.run_dir / "metrics.csv"))
    assert rows == comparable(read_metrics(tmp_path / "cut" / "metrics.csv"))
    plain = comparable(read_metrics(train(tiny_config(extra=cfg), out=tmp_path / "plain", tensorboard=False).run_dir / "metrics.csv"))
    assert plain[:2] == rows[:2] and plain[3] != rows[3]  # the parameter does change what is learned


def test_a_resume_inside_a_segment_without_its_replay_would_not_be_exact(tmp_path):
    # What the replay is for: the same checkpoint with its record of the segment dropped resumes
    # from a reset, and the run then learns from other episodes.
    cfg = [*HALF, "train.iterations=4", "train.checkpoint_every=1"]
    full = train(tiny_config(extra=cfg), out=tmp_path / "full", tensorboard=False)
    state = load_checkpoint(tmp_path / "full" / "checkpoints" / "iter_000003.pt")
    expected = read_metrics(full.run_dir / "metrics.csv")[3]
    for drop, same in ((False, True), (True, False)):
        trainer = Trainer(tiny_config(extra=cfg))
        trainer.load_state_dict(state | ({"collector": {}} if drop else {}))
        got = trainer.run_iteration()
        assert (got["train/policy_loss"] == expected["train/policy_loss"]) is same


def test_longer_segments_count_each_envs_episode_where_each_round_of_episodes_ends(tmp_path):
    # Two episodes per env between seeded resets: segments of 4 iterations, one warm-up each, and
    # every 2 iterations (a round) each env has completed one more whole episode.
    result = train(tiny_config(extra=[*HALF, "ppo.segment_episodes=2", "train.iterations=4"]), out=tmp_path / "run", tensorboard=False)
    collector = Trainer(tiny_config(extra=[*HALF, "ppo.segment_episodes=2"])).collector
    assert isinstance(collector, SegmentCollector) and (collector.segment, collector.round) == (4, 2)
    rows = read_metrics(result.run_dir / "metrics.csv")
    assert [r["rollout/episodes"] for r in rows] == [0.0, 8.0, 0.0, 8.0]  # 8 envs, one whole episode each per round
    assert math.isfinite(rows[1]["rollout/reward_mean"]) and math.isfinite(rows[3]["rollout/reward_mean"])


def test_interrupt_inside_a_longer_segment_saves_the_last_iteration_and_resume_is_exact(tmp_path):
    cfg = [*HALF, "ppo.segment_episodes=2", "train.iterations=8", "train.checkpoint_every=1"]
    full = train(tiny_config(extra=cfg), out=tmp_path / "full", tensorboard=False)
    with pytest.raises(TrainingInterrupted) as stop:
        train(tiny_config(extra=cfg), out=tmp_path / "cut", tensorboard=False, callbacks=[InterruptAt(7)])
    assert stop.value.iteration == 7  # three collections into the second segment of 4
    train(resume=tmp_path / "cut", tensorboard=False)
    assert comparable(read_metrics(full.run_dir / "metrics.csv")) == comparable(read_metrics(tmp_path / "cut" / "metrics.csv"))


@pytest.mark.parametrize(
    "extra, words",
    [
        (["ppo.segment_episodes=2"], ["ppo.segment_episodes=2", "ppo.rollout_steps"]),
        ([*HALF, "ppo.segment_episodes=0"], ["ppo.segment_episodes=0", ">= 1"]),
    ],
)
def test_segment_episodes_needs_segments_and_a_positive_count(extra, words):
    with pytest.raises(HetmarlError) as err:
        tiny_config(extra=extra)
    assert all(w in str(err.value) for w in words) and "\n" not in str(err.value)


def test_a_format_1_checkpoint_inside_a_segment_resumes_exactly(tmp_path):
    # Format 1 kept the segment's records under collection_since_reset, each with its weights
    # under "state" and its shape; load_checkpoint reads it as format 2.
    cfg = [*HALF, "train.iterations=4", "train.checkpoint_every=1", "train.keep_checkpoints=4"]
    full = train(tiny_config(extra=cfg), out=tmp_path / "full", tensorboard=False)
    path = tmp_path / "full" / "checkpoints" / "iter_000003.pt"
    state = load_checkpoint(path)
    (record,) = state.pop("collector")["since_reset"]
    old = {"seed": record["seed"], "state": record["weights"], "overrides": record["overrides"], "shape": [100, 200, 2]}
    torch.save(state | {"format_version": 1, "collection_since_reset": [old], "collection_pending": None}, path)
    assert load_checkpoint(path)["collector"]["since_reset"][0]["seed"] == record["seed"]
    trainer = Trainer(tiny_config(extra=cfg))
    trainer.load_state_dict(load_checkpoint(path))
    got = trainer.run_iteration()
    assert got["train/policy_loss"] == read_metrics(full.run_dir / "metrics.csv")[3]["train/policy_loss"]
