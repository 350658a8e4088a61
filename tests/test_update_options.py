"""The update's speed options (``train.precision``, ``train.compile``) change how the loss is
computed, not what it is: same loss and gradients within the option's rounding, float32 state."""

import pytest
import torch
import yaml

from conftest import TINY, tiny_config
from hetmarl.envs import TeamEnv
from hetmarl.machine import bf16_native
from hetmarl.models import build_model
from hetmarl.ppo import collect, make_batch
from hetmarl.ppo.update import ppo_loss, update
from hetmarl.training import Trainer, train
from hetmarl.training.loss_fn import make_loss_fn


def team(model="hetgppo", hidden=32):
    cfg = tiny_config("give_way", model, extra=[f"model.hidden={hidden}"])
    env = TeamEnv(cfg.env, num_envs=4, device="cpu", seed=0)
    torch.manual_seed(0)
    net = build_model(cfg.model, env)
    rollout, _ = collect(env, net, 50, torch.Generator().manual_seed(0))
    with torch.no_grad():  # move the policy away from the one that collected, so that the KL is not 0
        for p in net.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return cfg, net, make_batch(rollout, cfg.ppo)


def loss_and_grads(loss_fn, net, batch, cfg, kl_coeff=0.3):
    net.zero_grad(set_to_none=True)
    loss, stats = loss_fn(net, batch, cfg.ppo, kl_coeff)
    loss.backward()
    return loss.detach(), stats, {name: p.grad.clone() for name, p in net.named_parameters()}


def test_bf16_forward_keeps_the_loss_and_gradients_float32_and_close_to_fp32():
    cfg, net, batch = team()
    ref_loss, _, ref_grads = loss_and_grads(ppo_loss, net, batch, cfg)
    loss, stats, grads = loss_and_grads(make_loss_fn("bf16", False, torch.device("cpu")), net, batch, cfg)
    assert loss.dtype == torch.float32 and all(s.dtype == torch.float32 for s in stats.values())
    assert all(g.dtype == torch.float32 for g in grads.values())
    # bf16 keeps 8 bits of mantissa: the loss agrees to about 1 %, and so does the gradient's direction.
    torch.testing.assert_close(loss, ref_loss, rtol=3e-2, atol=3e-3)
    flat, ref_flat = torch.cat([g.flatten() for g in grads.values()]), torch.cat([g.flatten() for g in ref_grads.values()])
    assert torch.nn.functional.cosine_similarity(flat, ref_flat, dim=0) > 0.99
    assert not torch.equal(flat, ref_flat)  # it did run in bf16


def test_bf16_update_leaves_parameters_and_adam_state_float32():
    cfg, net, batch = team()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    update(net, optimizer, batch, cfg.ppo, 0.2, torch.Generator().manual_seed(0), loss_fn=make_loss_fn("bf16", False, torch.device("cpu")))
    assert all(p.dtype == torch.float32 for p in net.parameters())
    state = [t for s in optimizer.state.values() for t in s.values() if isinstance(t, torch.Tensor) and t.is_floating_point()]
    assert state and all(t.dtype == torch.float32 for t in state)


def test_auto_precision_is_bf16_exactly_where_the_cpu_has_it():
    cfg, net, batch = team()
    auto, _, _ = loss_and_grads(make_loss_fn("auto", False, torch.device("cpu")), net, batch, cfg)
    fp32, _, _ = loss_and_grads(ppo_loss, net, batch, cfg)
    assert torch.equal(auto, fp32) != bf16_native(torch.device("cpu"))


def test_compiled_loss_matches_eager_loss_and_gradients():
    pytest.importorskip("torch._inductor")
    cfg, net, batch = team("gppo", hidden=16)
    ref_loss, ref_stats, ref_grads = loss_and_grads(ppo_loss, net, batch, cfg)
    compiled = make_loss_fn("fp32", True, torch.device("cpu"))
    for kl_coeff in (0.3, 0.45):  # a changed coefficient is an input, not a recompilation
        loss, stats, grads = loss_and_grads(compiled, net, batch, cfg, kl_coeff)
    torch.testing.assert_close(stats["kl"], ref_stats["kl"], rtol=1e-5, atol=1e-6)
    loss_03, _, grads_03 = loss_and_grads(compiled, net, batch, cfg, 0.3)
    torch.testing.assert_close(loss_03, ref_loss, rtol=1e-5, atol=1e-6)
    for name, g in grads_03.items():
        torch.testing.assert_close(g, ref_grads[name], rtol=1e-4, atol=1e-6, msg=name)
    assert not torch.equal(loss, loss_03)  # 0.45 gave another loss: the coefficient was not frozen in


def test_compile_without_a_cpp_compiler_is_one_line_before_anything_is_written(monkeypatch, tmp_path, capsys):
    pytest.importorskip("torch._inductor")
    from torch._inductor import config as inductor

    from hetmarl.cli import main

    monkeypatch.setattr(inductor.cpp, "cxx", (None, "no-such-cxx-compiler"))
    monkeypatch.delenv("TORCH_INDUCTOR_INSTALL_GXX", raising=False)
    out = tmp_path / "run"
    sets = [a for kv in [*TINY, "train.compile=true"] for a in ("--set", kv)]
    code = main(["train", "het_mass", "--out", str(out), "--no-progress", *sets])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "'no-such-cxx-compiler'" in err[0] and "train.compile=false" in err[0]
    assert not out.exists()


def test_trainer_builds_the_loss_its_config_asks_for():
    cfg = tiny_config("het_mass", "hetgppo", extra=["train.precision=bf16"])
    trainer = Trainer(cfg)
    assert trainer.loss_fn is not ppo_loss
    metrics = trainer.run_iteration()
    assert torch.isfinite(torch.tensor(metrics["train/policy_loss"]))
    assert Trainer(tiny_config("het_mass", "hetgppo")).loss_fn is ppo_loss


def test_a_run_records_what_precision_auto_resolved_to(tmp_path):
    cfg = tiny_config("het_mass", "gppo", extra=["train.precision=auto", "train.iterations=1"])
    train(cfg, out=tmp_path / "run", tensorboard=False)
    recorded = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())["train"]["precision"]
    assert recorded == ("bf16" if bf16_native(torch.device("cpu")) else "fp32")  # a resume reads this, on any machine
    assert cfg.train.precision == "auto"  # the caller's config is left as it was
