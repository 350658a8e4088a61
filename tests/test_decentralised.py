"""Training that stays decentralisable: with per-agent parameters, agent j's update depends on
agent k's loss only through messages (here there are none), and a shared model trains as before."""

import importlib
import math

import pytest
import torch

from hetmarl.config import ModelConfig, PPOConfig
from hetmarl.models import ActorCritic
from hetmarl.ppo import distributions as D
from hetmarl.ppo.update import Batch, kl_coefficients, ppo_loss, update

U = importlib.import_module("hetmarl.ppo.update")  # the module (the package exports its update function)
SPLIT = U.split_parameters  # kept: a test below replaces it with the old global view

A, OBS, ACT, N = 3, 8, 2, 64
LOUD = 2  # the agent whose loss is scaled
# Clipping binds (gradient norms are about 1-2), and several minibatch steps let Adam see it.
CFG = PPOConfig(minibatch_size=16, epochs=2, lr=1e-2, max_grad_norm=0.2)


def model_and_batch(name: str, loud: float = 1.0, stale: float = 0.0, comm_range: float | None = 0.0, critic: str = "separate"):
    """A fresh model (same seed every time) and a batch of its own samples. Agent LOUD's
    advantages are multiplied by ``loud`` and its recorded means shifted by ``stale`` (as if an
    older policy had acted: a large KL). comm_range 0: no agent hears another."""
    torch.manual_seed(0)
    model = ActorCritic(ModelConfig(name=name, hidden=16, critic=critic), A, OBS, ACT, slice(0, 2), slice(2, 4), comm_range)
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(N, A, OBS, generator=g)
    with torch.no_grad():
        mean, log_std, _ = model(obs)
    actions = mean + torch.randn(mean.shape, generator=g)
    advantages = torch.randn(N, A, generator=g)
    advantages[:, LOUD] *= loud
    mean[:, LOUD] += stale
    batch = Batch(obs, actions, D.log_prob(actions, mean, log_std), mean, log_std, advantages, torch.randn(N, A, generator=g))
    return model, batch


def train_twice(name: str, loud: float, kl_coeff, cfg: PPOConfig = CFG, stale: float = 0.0):
    """Two PPO updates (the second with the coefficients the first adapted); the final model."""
    model, batch = model_and_batch(name, loud, stale)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    shuffler = torch.Generator().manual_seed(3)
    coeffs = []
    for _ in range(2):
        kl_coeff, _ = update(model, optimizer, batch, cfg, kl_coeff, shuffler)
        coeffs.append(kl_coeff)
    return model, coeffs


def agent_slices(model, agent: int) -> list[torch.Tensor]:
    per_agent, shared = SPLIT(model)
    assert not shared  # hetgppo: every parameter belongs to one agent
    return [p.detach()[agent].clone() for p in per_agent]


def quiet_agents_equal(a, b) -> bool:
    return all(torch.equal(x, y) for j in range(A) if j != LOUD for x, y in zip(agent_slices(a, j), agent_slices(b, j)))


def global_clip(monkeypatch):
    """Today's behaviour before issue 8: every parameter under one clip."""
    monkeypatch.setattr(U, "split_parameters", lambda model: ([], list(model.parameters())))


def test_a_loud_agent_does_not_change_the_others_updates():
    per_agent = kl_coefficients(0.2, A)
    quiet, _ = train_twice("hetgppo", 1.0, per_agent)
    loud, coeffs = train_twice("hetgppo", 100.0, per_agent)
    assert quiet_agents_equal(quiet, loud)  # bit for bit
    assert not all(torch.equal(x, y) for x, y in zip(agent_slices(quiet, LOUD), agent_slices(loud, LOUD)))
    assert coeffs[-1].shape == (A,)


def test_with_one_global_clip_the_loud_agent_would_change_the_others(monkeypatch):
    global_clip(monkeypatch)
    per_agent = kl_coefficients(0.2, A)
    quiet, _ = train_twice("hetgppo", 1.0, per_agent)
    loud, _ = train_twice("hetgppo", 100.0, per_agent)
    assert not quiet_agents_equal(quiet, loud)
    drift = max(float((x - y).abs().max()) for x, y in zip(agent_slices(quiet, 0), agent_slices(loud, 0)))
    assert drift > 1e-4


def test_with_one_team_kl_coefficient_a_stale_agent_would_change_the_others():
    # No clipping, so only the KL coefficient can couple the agents. The target is the quiet
    # team's KL; agent LOUD's data from an older policy lifts the team's mean KL far above it.
    cfg = PPOConfig(minibatch_size=16, epochs=2, lr=1e-2, max_grad_norm=None)
    probe, batch = model_and_batch("hetgppo")
    _, stats = update(probe, torch.optim.Adam(probe.parameters(), lr=cfg.lr), batch, cfg, 0.2, torch.Generator().manual_seed(3))
    cfg.kl_target = stats["kl"]
    quiet_team, team_coeffs_quiet = train_twice("hetgppo", 1.0, 0.2, cfg)
    stale_team, team_coeffs_stale = train_twice("hetgppo", 1.0, 0.2, cfg, stale=1.0)
    assert team_coeffs_quiet[0].item() == 0.2 and team_coeffs_stale[0].item() == 0.2 * 1.5
    assert not quiet_agents_equal(quiet_team, stale_team)  # the second update saw the raised coefficient
    quiet, _ = train_twice("hetgppo", 1.0, kl_coefficients(0.2, A), cfg)
    stale, coeffs = train_twice("hetgppo", 1.0, kl_coefficients(0.2, A), cfg, stale=1.0)
    assert quiet_agents_equal(quiet, stale)
    assert coeffs[0][LOUD] == 0.2 * 1.5 and all(coeffs[0][j] <= 0.2 for j in range(A) if j != LOUD)


def old_update(model, optimizer, batch, cfg, kl_coeff: float, generator):
    """The reference: plain PPO with one team coefficient and one clip per network (the policy's
    and, where it has parameters of its own, the critic's)."""
    critic = {id(p) for p in model.critic_parameters()}
    networks = [[p for p in model.parameters() if id(p) not in critic], [p for p in model.parameters() if id(p) in critic]]
    n, mb_size = len(batch), min(cfg.minibatch_size, len(batch))
    kl_total, steps = 0.0, 0
    for _ in range(cfg.epochs):
        perm = torch.randperm(n, generator=generator)
        for start in range(0, n - mb_size + 1, mb_size):
            loss, stats = ppo_loss(model, batch.take(perm[start : start + mb_size]), cfg, kl_coeff)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            for params in networks:
                if params:
                    torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm or math.inf)
            optimizer.step()
            kl_total, steps = kl_total + stats["kl"].detach(), steps + 1
    kl = float(kl_total) / steps
    return kl_coeff * 1.5 if kl > 2 * cfg.kl_target else kl_coeff * 0.5 if kl < 0.5 * cfg.kl_target else kl_coeff


@pytest.mark.parametrize("name, critic", [("gppo", "separate"), ("gppo", "shared"), ("mappo", "separate")])
def test_a_shared_model_trains_as_plain_ppo_with_one_clip_per_network(name, critic):
    cfg = PPOConfig(minibatch_size=16, epochs=2, lr=1e-2, max_grad_norm=0.5, kl_target=1e-4)
    runs = []
    for step in (update, old_update):
        model, batch = model_and_batch(name, comm_range=None, critic=critic)
        optimizer, shuffler = torch.optim.Adam(model.parameters(), lr=cfg.lr), torch.Generator().manual_seed(3)
        coeff = kl_coefficients(0.2, 1) if step is update else 0.2
        for _ in range(2):
            coeff = step(model, optimizer, batch, cfg, coeff, shuffler)
            coeff = coeff[0] if isinstance(coeff, tuple) else coeff
        runs.append((model, float(coeff[0]) if isinstance(coeff, torch.Tensor) else coeff))
    (new, new_coeff), (old, old_coeff) = runs
    assert new_coeff == old_coeff == 0.2 * 1.5 * 1.5
    for a, b in zip(new.parameters(), old.parameters()):
        assert torch.equal(a, b)


def test_old_checkpoints_one_float_is_given_to_every_agent():
    assert kl_coefficients(0.03, 3).tolist() == [0.03] * 3
    assert kl_coefficients(torch.tensor([0.5, 0.25]), 2).tolist() == [0.5, 0.25]
    with pytest.raises(ValueError, match="2 KL coefficients"):
        kl_coefficients(torch.tensor([0.5, 0.25]), 3)


def test_a_trainer_loads_an_old_checkpoints_single_kl_coefficient(tiny):
    from hetmarl.training import Trainer

    trainer = Trainer(tiny())  # hetgppo on het_mass: two agents, a coefficient each
    assert trainer.kl_coeff.shape == (2,)
    state = trainer.state_dict()
    state["kl_coeff"] = 0.05  # what checkpoints held before
    trainer.load_state_dict(state)
    assert trainer.kl_coeff.tolist() == [0.05, 0.05]
    assert Trainer(tiny(model="gppo")).kl_coeff.shape == (1,)


@pytest.mark.parametrize("name", ["gppo", "hetgppo"])
def test_a_large_value_loss_never_shrinks_the_policys_step_of_a_separate_critic(name):
    """The critic's gradient is clipped apart from the policy's: scaling the value loss a
    thousandfold leaves every policy parameter exactly where it was."""
    policies = []
    for vf_coeff in (1.0, 1000.0):
        cfg = PPOConfig(minibatch_size=16, epochs=2, lr=1e-2, max_grad_norm=0.2, vf_coeff=vf_coeff)
        model, batch = model_and_batch(name, comm_range=None, critic="separate")
        optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        update(model, optimizer, batch, cfg, kl_coefficients(0.2, 1 if name == "gppo" else A), torch.Generator().manual_seed(3))
        critic = {id(p) for p in model.critic_parameters()}
        policies.append([p.detach().clone() for p in model.parameters() if id(p) not in critic])
    assert all(torch.equal(a, b) for a, b in zip(*policies))
