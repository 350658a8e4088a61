"""End to end: a short real training improves the team, and the curriculum hook works."""

import pytest

from hetmarl.curriculum import GiveWayCollisionCurriculum
from hetmarl.evaluate import evaluate
from hetmarl.presets import resolve_config
from hetmarl.training import Trainer, train


def test_het_mass_reward_measurably_improves(tmp_path):
    cfg = resolve_config(
        "het_mass",
        "fast",
        overrides=[
            "model.name=hetgppo",
            "train.update_threads=1",
            "train.iterations=14",
            "train.checkpoint_every=1",
            "train.keep_checkpoints=100",
        ],
    )
    result = train(cfg, out=tmp_path / "run", tensorboard=False)
    ckpts = result.run_dir / "checkpoints"
    # Same evaluation episodes (same seeds, so the same sampled masses) for both checkpoints.
    before = [evaluate(result.run_dir, 50, checkpoint=str(ckpts / "iter_000001.pt"), seed=s)["reward_mean"] for s in (1, 2)]
    after = [evaluate(result.run_dir, 50, checkpoint=str(ckpts / "iter_000014.pt"), seed=s)["reward_mean"] for s in (1, 2)]
    assert sum(after) / 2 > sum(before) / 2 + 10.0, (before, after)
    assert min(after) > 0  # positive return: some agent is pushing efficiently


def test_give_way_curriculum_switches_on_and_survives_checkpoints():
    cfg = resolve_config(
        "give_way", "fast", overrides=["train.curriculum=give_way_collision", "ppo.batch_size=1000", "ppo.minibatch_size=500"]
    )
    trainer = Trainer(cfg)
    (curriculum,) = [cb for cb in trainer.callbacks if isinstance(cb, GiveWayCollisionCurriculum)]
    assert trainer.env.scenario_param("passage_collision_penalty") == 0
    curriculum.on_iteration_end(trainer, 0, {"rollout/pos_rew": 5.0})  # not solved yet
    curriculum.on_iteration_start(trainer, 1)
    assert trainer.env.scenario_param("passage_collision_penalty") == 0
    curriculum.on_iteration_end(trainer, 1, {"rollout/pos_rew": 8.5})  # solved: penalise recess collisions
    curriculum.on_iteration_start(trainer, 2)
    assert trainer.env.scenario_param("passage_collision_penalty") == pytest.approx(-0.1)
    assert curriculum.metrics() == {"curriculum/passage_penalty_on": 1.0}

    resumed = Trainer(cfg)
    resumed.load_state_dict(trainer.state_dict())
    resumed.callbacks[0].on_iteration_start(resumed, 3)
    assert resumed.env.scenario_param("passage_collision_penalty") == pytest.approx(-0.1)


def test_give_way_iteration_logs_positional_reward_and_success(tmp_path):
    cfg = resolve_config("give_way", "fast", overrides=["ppo.batch_size=1000", "ppo.minibatch_size=500", "train.iterations=1"])
    result = train(cfg, out=tmp_path / "run", tensorboard=False)
    m = result.metrics
    assert m["rollout/episodes"] == 2 and 0.0 <= m["rollout/success"] <= 1.0
    assert "rollout/pos_rew" in m and "train/kl" in m and m["time/frames"] == 1000


TINY_GIVE_WAY = ["env.max_steps=20", "ppo.batch_size=40", "ppo.minibatch_size=40", "ppo.epochs=1", "train.iterations=8"]


def test_a_solved_task_stops_training_with_a_checkpoint(tmp_path):
    from hetmarl.logger import read_metrics
    from hetmarl.training import STOP_WINDOW

    # Success 0 always reaches a threshold of 0: the run stops once STOP_WINDOW iterations reached it.
    cfg = resolve_config("give_way", "fast", overrides=[*TINY_GIVE_WAY, "train.stop_at_success=0.0", "train.checkpoint_every=100"])
    result = train(cfg, out=tmp_path / "run", tensorboard=False)
    assert result.iterations == STOP_WINDOW < cfg.train.iterations
    assert [r["iteration"] for r in read_metrics(result.run_dir / "metrics.csv")] == list(range(1, STOP_WINDOW + 1))
    assert (result.run_dir / "checkpoints" / f"iter_{STOP_WINDOW:06d}.pt").is_file()  # saved where it stopped
    # Rollouts of half an episode end episodes every other iteration: those in between (success
    # NaN) neither count nor break the run of solved iterations.
    halves = [*TINY_GIVE_WAY, "ppo.rollout_steps=10", "ppo.batch_size=20", "ppo.minibatch_size=20", "train.stop_at_success=0.0"]
    cfg = resolve_config("give_way", "fast", overrides=halves)
    assert train(cfg, out=tmp_path / "halves", tensorboard=False).iterations == 2 * STOP_WINDOW
    # A threshold no untrained team reaches leaves the run to its full budget.
    cfg = resolve_config("give_way", "fast", overrides=[*TINY_GIVE_WAY, "train.stop_at_success=1.0", "train.iterations=4"])
    assert train(cfg, out=tmp_path / "full", tensorboard=False).iterations == 4


@pytest.mark.parametrize("value", ["1.5", "-0.1", "true", "fast"])
def test_stop_at_success_out_of_range_is_one_line(value):
    from hetmarl.errors import HetmarlError

    with pytest.raises(HetmarlError, match=r"train.stop_at_success(=.*\[0, 1\]| must be a number)"):
        resolve_config("give_way", "fast", overrides=[f"train.stop_at_success={value}"])


def test_stop_at_success_needs_a_success_signal():
    from hetmarl.errors import HetmarlError

    cfg = resolve_config("het_mass", "fast", overrides=["train.stop_at_success=0.9", "ppo.batch_size=200"])
    with pytest.raises(HetmarlError, match="het_mass has none"):
        Trainer(cfg)
