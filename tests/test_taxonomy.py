"""``hetmarl taxonomy``: the paper's classes (§2) from the agents' bodies, the SND of the trained
policies and the agents' reward signals, on the paper's scenarios and tiny real runs."""

import json

import pytest

from conftest import tiny_config
from hetmarl.analysis.taxonomy import ACTION_RANGE, SND_FRACTION, classify, taxonomy
from hetmarl.cli import main
from hetmarl.envs import TeamEnv
from hetmarl.envs.physical_attributes import physical_attributes
from hetmarl.presets import resolve_config
from hetmarl.training import train

SHORT = ["env.max_steps=50", "ppo.batch_size=100", "ppo.minibatch_size=50", "train.iterations=1"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Tiny real runs: HetGPPO on het_mass (3 iterations), GPPO on give_way and HetGPPO on a
    navigation whose agents are paid their own progress (1 iteration of 50-step episodes each)."""
    root = tmp_path_factory.mktemp("taxonomy")

    def run(name, scenario, model, extra=()):
        return train(tiny_config(scenario, model, extra), out=root / name, tensorboard=False, progress=False).run_dir

    own = [*SHORT, "env.kwargs.n_agents=2", "env.kwargs.shared_rew=false"]
    return {
        "hetgppo": run("hetgppo", "het_mass", "hetgppo"),
        "gppo_give_way": run("gppo_give_way", "give_way", "gppo", SHORT),
        "own_rewards": run("own_rewards", "navigation", "hetgppo", own),
    }


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- the classes
@pytest.mark.parametrize(
    "physical, behavioural, shared, classes",
    [
        (False, False, True, ["homogeneous"]),
        (False, False, False, ["homogeneous"]),
        (True, False, True, ["P\\B"]),
        (True, True, True, ["P∩B_s"]),
        (True, True, False, ["P∩B_d"]),
        (False, True, True, ["B_s\\P"]),
        (False, True, False, ["B_d\\P"]),
        (True, None, True, ["P\\B", "P∩B_s"]),
        (False, None, False, ["homogeneous", "B_d\\P"]),
    ],
)
def test_the_papers_classes(physical, behavioural, shared, classes):
    assert classify(physical, behavioural, shared) == classes


def test_physical_attributes_are_plain_values_of_the_current_reset():
    env = TeamEnv(resolve_config("het_mass").env, num_envs=1, seed=0)
    masses = []
    for seed in (0, 1):
        env.seed(seed)
        env.reset()
        attrs = physical_attributes(env)
        json.dumps(attrs)  # plain values only
        masses.append([a["mass"] for a in attrs])
    assert masses[0] != masses[1]  # het_mass draws both masses on every reset
    assert 3 <= masses[0][0] <= 5 and 1 <= masses[0][1] <= 3  # heavy 4 ± 1, light 2 ± 1
    assert attrs[0]["u_range"] == 1.0  # one number for its 2 equal action dimensions
    assert attrs[0]["obs_size"] == attrs[1]["obs_size"] and attrs[0]["shape"] == "Sphere"


# --------------------------------------------------------------------------- scenarios alone
def test_het_mass_is_physical_its_masses_differ():
    t = taxonomy("het_mass", episodes=1)
    assert t.kind == "scenario" and t.physical["heterogeneous"]
    assert list(t.physical["differs"]) == ["mass"] and "mass" in t.physical["drawn_per_reset"]
    assert t.behavioural["heterogeneous"] is None and "no trained run" in t.behavioural["note"]
    assert t.objective["shared"] and t.objective["policy"] == "uniformly random actions"
    assert t.classes == ["P\\B", "P∩B_s"]


def test_give_way_is_not_physical():
    t = taxonomy("give_way", episodes=1)
    assert not t.physical["heterogeneous"] and t.physical["differs"] == {}
    assert t.objective["shared"] and t.objective["steps"] == 500
    assert t.classes == ["homogeneous", "B_s\\P"]


def test_joint_passage_size_is_physical_its_sizes_differ():
    t = taxonomy("joint_passage_size", episodes=1)
    assert list(t.physical["differs"]) == ["radius"] and t.physical["drawn_per_reset"] == {}
    small, big = t.physical["differs"]["radius"]
    assert big == pytest.approx(3 * small, rel=1e-3)
    assert t.classes == ["P\\B", "P∩B_s"]


# --------------------------------------------------------------------------- trained runs
def test_trained_hetgppo_on_het_mass_is_p_and_b_s(runs):
    t = taxonomy(runs["hetgppo"], episodes=2)
    # Three tiny iterations suffice: separately initialised agents, then trained apart, give an
    # SND well above 1 % of the action range (about 0.18 against 0.02 when this was written).
    assert t.behavioural["snd"] > t.behavioural["threshold"] == SND_FRACTION * ACTION_RANGE
    assert t.objective["shared"] and t.classes == ["P∩B_s"]
    # The threshold is a real parameter: above the team's SND, the same team is not B.
    strict = taxonomy(runs["hetgppo"], episodes=2, snd_fraction=t.behavioural["snd"] / ACTION_RANGE * 1.01)
    assert strict.behavioural["heterogeneous"] is False and strict.classes == ["P\\B"]


def test_gppo_on_give_way_shares_parameters_so_is_not_b(runs):
    t = taxonomy(runs["gppo_give_way"], episodes=1)
    assert t.behavioural["snd"] == 0.0 and t.behavioural["shared_parameters"]
    assert "hetmarl typing" in t.behavioural["note"]  # apparent heterogeneity is typing's question
    assert t.classes == ["homogeneous"]


def test_agents_paid_their_own_progress_have_different_objectives(runs):
    t = taxonomy(runs["own_rewards"], episodes=2)
    assert t.objective["declared_shared"] is False
    assert not t.objective["shared"] and t.objective["unequal_steps"] > 0
    assert t.classes[0] in ("homogeneous", "B_d\\P")  # B depends on how far one iteration moved them


# --------------------------------------------------------------------------- command line
def test_cli_on_a_run_and_on_a_scenario(runs, capsys):
    code, out, _ = run_cli(capsys, "taxonomy", runs["hetgppo"], "--episodes", "2", "--json")
    assert code == 0
    result = json.loads(out)
    assert set(result) == {"subject", "kind", "scenario", "model", "classes", "physical", "behavioural", "objective"}
    assert result["kind"] == "run" and result["classes"] == ["P∩B_s"]
    code, out, _ = run_cli(capsys, "taxonomy", "het_mass", "--episodes", "1")
    assert code == 0
    assert "one of P\\B, P∩B_s (B unknown)" in out and "mass:" in out and "no trained run" in out


@pytest.mark.parametrize(
    "argv, words",
    [
        (["no_such_scenario"], ["unknown scenario", "no_such_scenario", "no run directory"]),
        (["{empty}"], ["not a run directory", "config.yaml"]),
        (["{empty}/missing"], ["not a run directory"]),
        (["het_mass", "--episodes", "0"], ["--episodes 0"]),
        (["het_mass", "--snd-fraction", "-1"], ["--snd-fraction -1"]),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, words, tmp_path, capsys):
    code, out, err = run_cli(capsys, "taxonomy", *[a.format(empty=tmp_path) for a in argv])
    assert code == 2 and not out
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]


# --------------------------------------------------------------------------- declared and sampled objectives
@pytest.mark.parametrize("episodes", [2, 20])
def test_a_declared_reward_flag_is_read_whatever_its_name_and_wins_over_the_sample(episodes):
    t = taxonomy("dispersion", episodes=episodes)  # dispersion names its flag share_reward (False by default)
    o = t.objective
    assert (o["declared_flag"], o["declared_shared"], o["basis"], o["shared"]) == ("share_reward", False, "declared", False)
    assert not any("B_s" in c for c in t.classes), t.classes
    assert "the scenario declares share_reward=False" in t.report()


def test_a_declaration_the_sample_does_not_show_is_said_not_contradicted():
    t = taxonomy("discovery", episodes=2)  # random actions rarely cover a target: the rewards look equal
    o = t.objective
    assert o["declared_flag"] == "shared_reward" and o["shared"] is False and not any("B_s" in c for c in t.classes)
    line = t.report().splitlines()[-1]
    assert "different (B_d): the scenario declares shared_reward=False" in line and "shared (B_s)" not in line
    if o["sampled_shared"]:
        assert "the sample alone would say otherwise" in line


def test_a_sampled_verdict_says_how_sure_it_is(runs, monkeypatch):
    shared = taxonomy("het_mass", episodes=2)  # no flag: the sample decides
    o = shared.objective
    assert o["basis"] == "sampled" and o["declared_flag"] is None and o["shared"] and o["agreement"] == 1.0
    assert o["undetected_share"] == pytest.approx(1 - 0.05 ** (1 / 2))
    line = shared.report().splitlines()[-1]
    assert "sampled (the scenario declares no flag)" in line and "of 2 episodes" in line
    assert "a difference in more than 78% of episodes would have shown with 95% probability" in line
    monkeypatch.setattr(TeamEnv, "shares_reward", lambda self: None)  # the same rewards, without the flag
    different = taxonomy(runs["own_rewards"], episodes=2)
    o = different.objective
    assert o["basis"] == "sampled" and not o["shared"] and o["episodes_differing"] >= 1 and o["undetected_share"] is None
    line = different.report().splitlines()[-1]
    assert f"in {o['episodes_differing']} of 2 episodes" in line and "one unequal step is proof" in line
