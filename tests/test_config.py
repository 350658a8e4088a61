"""Config layering and validation: every bad value is named, with what would be valid."""

import pytest

from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.presets import PRESETS, resolve_config


def test_paper_preset_has_the_appendix_values():
    cfg = resolve_config("give_way", "paper")
    p = cfg.ppo
    assert (p.batch_size, p.minibatch_size, p.epochs, p.lr, p.clip) == (60_000, 4_096, 40, 5e-5, 0.2)
    assert (p.gamma, p.gae_lambda, p.entropy_coeff, p.kl_coeff, p.kl_target) == (0.99, 0.9, 0.0, 0.01, 0.01)
    assert (cfg.model.hidden, cfg.model.activation) == (128, "relu")  # the authors' model
    fast = resolve_config("give_way", "fast").model
    assert (fast.hidden, fast.activation) == (128, "relu")  # both presets train the authors' model


def test_scenario_defaults_then_overrides():
    cfg = resolve_config("give_way", "fast", overrides=["env.kwargs.final_reward=0.02", "ppo.lr=3e-4"])
    assert cfg.env.max_steps == 500
    assert cfg.env.obs_noise == 0.05  # original training noise for give_way
    assert cfg.env.kwargs["final_reward"] == 0.02
    assert cfg.ppo.lr == 3e-4


def test_yaml_file_layer(tmp_path):
    f = tmp_path / "exp.yaml"
    f.write_text("model:\n  hidden: 32\nppo:\n  epochs: 3\nenv:\n  kwargs:\n    mass_noise: 0.5\n")
    cfg = resolve_config("het_mass", "fast", file=f)
    assert (cfg.model.hidden, cfg.ppo.epochs, cfg.env.kwargs["mass_noise"]) == (32, 3, 0.5)


@pytest.mark.parametrize(
    "override, words",
    [
        ("ppo.lrr=1", ["ppo.lrr", "lr"]),
        ("optim.lr=1", ["optim.lr", "ppo.*"]),
        ("ppo.gamma=1.5", ["ppo.gamma", "[0, 1]"]),
        ("ppo.epochs=0", ["ppo.epochs", ">= 1"]),
        ("ppo.epochs=2.5", ["ppo.epochs", "integer"]),
        ("model.name=transformer", ["transformer", "hetgppo"]),
        ("model.activation=sigmoid", ["sigmoid", "tanh"]),
        ("env.obs_noise=-0.1", ["env.obs_noise", ">= 0"]),
        ("env.kwargs.obs_noise=0.1", ["env.obs_noise"]),
        ("train.device=tpu", ["tpu", "cuda"]),
        ("train.precision=fp16", ["train.precision", "bf16"]),
        ("train.compile=maybe", ["train.compile", "true or false"]),
        ("ppo.lr=fast", ["ppo.lr", "number"]),
        ("env.pos_slice=[3, 1]", ["env.pos_slice"]),
        ("train.curriculum=give_way_collision", ["give_way"]),
    ],
)
def test_bad_values_are_named(override, words):
    with pytest.raises(HetmarlError) as err:
        resolve_config("het_mass", "fast", overrides=[override])
    for w in words:
        assert w in str(err.value)


def test_unknown_preset_and_bad_file(tmp_path):
    with pytest.raises(HetmarlError, match="fast"):
        resolve_config("het_mass", "turbo")
    with pytest.raises(HetmarlError, match="does not exist"):
        resolve_config("het_mass", file=tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("ppo: [1, 2\n")
    with pytest.raises(HetmarlError, match="not valid YAML"):
        resolve_config("het_mass", file=bad)


def test_unknown_scenario_and_kwarg_typo():
    # VMAS itself only warns on an unknown kwarg (give_way's speed limit is v_range, not u_range).
    with pytest.raises(HetmarlError, match="v_range"):
        TeamEnv(resolve_config("give_way", overrides=["env.kwargs.u_range=0.5"]).env, 2)
    with pytest.raises(HetmarlError, match="unknown scenario 'giveway'.*give_way"):
        TeamEnv(resolve_config("giveway").env, 2)


def test_layout_that_does_not_fit():
    cfg = resolve_config("het_mass", overrides=["env.vel_slice=[3, 5]"])  # het_mass observes 4 values
    with pytest.raises(HetmarlError, match="env.vel_slice"):
        TeamEnv(cfg.env, 2)
    cfg = resolve_config("het_mass", overrides=["env.vel_slice=[1, 3]"])
    with pytest.raises(HetmarlError, match="overlap"):
        TeamEnv(cfg.env, 2)


def test_presets_only_name_existing_keys():
    for name in PRESETS:
        resolve_config("joint_passage", name)  # raises on an unknown key


def test_auto_device_is_cuda_exactly_when_cuda_is_available(monkeypatch):
    import torch

    from hetmarl.training.trainer import resolve_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == torch.device("cuda") and resolve_device("cpu") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    with pytest.raises(HetmarlError, match="no CUDA device"):
        resolve_device("cuda")


def test_a_removed_key_reads_at_its_off_value_and_is_one_line_otherwise():
    from hetmarl.config_text import config_from_dict

    cfg = resolve_config("het_mass", "fast")
    data = cfg.to_dict()
    data["train"] |= {"collect_workers": 1, "collect_ahead": False}  # as a config.yaml of an older run holds them
    assert config_from_dict(data) == cfg
    for key, value in (("collect_workers", 2), ("collect_ahead", True)):
        with pytest.raises(HetmarlError) as err:
            config_from_dict(cfg.to_dict() | {"train": cfg.to_dict()["train"] | {key: value}})
        assert f"train.{key}={value!r}" in str(err.value) and "no longer" in str(err.value) and "\n" not in str(err.value)
