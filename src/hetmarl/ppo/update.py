"""The PPO update of one iteration: clipped surrogate + adaptive KL penalty + value loss.

Losses are averaged over agents (as the reference implementation did), advantages are
standardised per agent over the whole batch, and the KL coefficient is adapted once per
iteration from the mean KL of its minibatches.

A model with per-agent parameters (HetGPPO) is trained as its agents would train apart: agent
k's update uses only its own loss and what reaches it through messages. So its gradient norm is
clipped per agent (agent k's gradient is the slice ``[k]`` of every per-agent ``AgentLinear``
tensor; shared layers, G = 1, keep one clip over all of them), and it has one KL coefficient per
agent, adapted from that agent's own KL. A global clip or coefficient would let one agent's large
loss shrink every other agent's step. A shared model keeps one clip and one coefficient.

Where the critic is a network of its own (``ActorCritic.critic_parameters``), its gradient is
clipped apart from the policy's, so that a large value loss never shrinks the policy's step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from hetmarl.config import PPOConfig
from hetmarl.errors import NonFiniteError
from hetmarl.models.layers import AgentLinear
from hetmarl.ppo import distributions as D
from hetmarl.ppo.gae import gae
from hetmarl.ppo.rollout import Rollout


@dataclass
class Batch:
    """Flat training samples: ``[N, A, ...]`` with N = T * E env-steps."""

    obs: torch.Tensor
    actions: torch.Tensor
    log_probs: torch.Tensor
    means: torch.Tensor
    log_stds: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor

    def __len__(self) -> int:
        return self.obs.shape[0]

    def take(self, idx: torch.Tensor) -> Batch:
        return Batch(**{f.name: getattr(self, f.name)[idx] for f in dataclasses.fields(self)})


def make_batch(rollout: Rollout, cfg: PPOConfig) -> Batch:
    """The rollout's samples with their advantages (standardised per agent) and value targets."""
    ends_return = rollout.terminated | rollout.at_limit if cfg.time_limit == "terminal" else rollout.terminated
    adv, returns = gae(rollout.rewards, rollout.values, rollout.next_values, ends_return, rollout.episode_end, cfg.gamma, cfg.gae_lambda)
    flat = lambda x: x.flatten(0, 1)  # noqa: E731  [T, E, ...] -> [N, ...]
    adv = flat(adv)
    adv = (adv - adv.mean(0)) / (adv.std(0) + 1e-8)  # per agent
    return Batch(
        flat(rollout.obs), flat(rollout.actions), flat(rollout.log_probs), flat(rollout.means), flat(rollout.log_stds), adv, flat(returns)
    )


def ppo_loss(
    model: torch.nn.Module, mb: Batch, cfg: PPOConfig, kl_coeff: float | torch.Tensor, autocast: torch.dtype | None = None
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The minibatch loss and its parts. ``kl_coeff``: one number for the team, or ``[A]``, one
    per agent, when the KL term is ``sum_k coeff_k KL_k / A`` (agent k's KL weighs on its own).
    ``autocast``: run the model's forward pass in that lower precision (bf16); the loss is
    computed from its outputs in float32, and parameters, gradients and Adam's state stay float32.
    The value loss is in units of ``model.value_unit`` where the model has one (the returns' std
    of ``ActorCritic`` with ``model.value_norm``), of returns otherwise.

    ``stats["kl_agents"]`` is ``[A]``, each agent's mean KL (for per-agent coefficients)."""
    with torch.autocast(mb.obs.device.type, dtype=autocast or torch.bfloat16, enabled=autocast is not None):
        mean, log_std, value = model(mb.obs)
    mean, log_std, value = mean.float(), log_std.float(), value.float()  # no-ops in float32
    log_prob = D.log_prob(mb.actions, mean, log_std)
    ratio = torch.exp(log_prob - mb.log_probs)
    surrogate = torch.min(ratio * mb.advantages, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * mb.advantages)
    policy_loss = -surrogate.mean()
    kl_each = D.kl_divergence(mb.means, mb.log_stds, mean, log_std)  # [mb, A]
    kl = kl_each.mean()
    kl_agents = kl_each.flatten(0, -2).mean(0)
    # A team coefficient multiplies the mean KL over agents and samples; per-agent ones each agent's mean.
    kl_term = (kl_coeff * kl_agents).mean() if isinstance(kl_coeff, torch.Tensor) else kl_coeff * kl
    value_loss = ((value - mb.returns) / getattr(model, "value_unit", 1.0)).pow(2).mean()
    entropy = D.entropy(log_std).mean()
    loss = policy_loss + kl_term + cfg.vf_coeff * value_loss - cfg.entropy_coeff * entropy
    if cfg.mean_penalty > 0:
        # On the pre-squash mean: a tanh_normal policy's own, or a squashed one undone by atanh
        # (clamped just short of +-1, where atanh is infinite), so that the penalty's gradient does
        # not vanish where the mean sits at its bound.
        squashed = getattr(model, "mean_is_squashed", True)
        pre_squash = torch.atanh(mean.clamp(-1 + 1e-6, 1 - 1e-6)) if squashed else mean
        loss = loss + cfg.mean_penalty * pre_squash.pow(2).mean()
    with torch.no_grad():
        clip_frac = ((ratio - 1).abs() > cfg.clip).float().mean()
    stats = {"policy_loss": policy_loss, "value_loss": value_loss, "kl": kl, "entropy": entropy, "clip_frac": clip_frac}
    stats["kl_agents"] = kl_agents
    return loss, stats


LossFn = Callable[[torch.nn.Module, Batch, PPOConfig, "float | torch.Tensor"], tuple[torch.Tensor, dict[str, torch.Tensor]]]


def split_parameters(model: torch.nn.Module) -> tuple[list[torch.nn.Parameter], list[torch.nn.Parameter]]:
    """(per-agent, shared) parameters: those of the ``AgentLinear`` layers with one group per
    agent (leading dim n_agents, agent k's slice ``[k]``), and all the others."""
    per_agent = [p for m in model.modules() if isinstance(m, AgentLinear) and not m.shared for p in (m.weight, m.bias)]
    ids = {id(p) for p in per_agent}
    return per_agent, [p for p in model.parameters() if id(p) not in ids]


@dataclass(frozen=True)
class ClipGroup:
    """Parameters whose gradient is clipped together (``clip_gradients``), split as
    ``split_parameters`` splits them."""

    per_agent: list[torch.nn.Parameter]
    shared: list[torch.nn.Parameter]


def clip_groups(model: torch.nn.Module) -> list[ClipGroup]:
    """The parameter sets clipped apart: the policy's and the critic's where the model's critic
    has parameters of its own (``critic_parameters``), all of the model's as one set otherwise."""
    per_agent, shared = split_parameters(model)
    critic_of = getattr(model, "critic_parameters", None)
    critic = {id(p) for p in critic_of()} if critic_of is not None else set()
    if not critic:
        return [ClipGroup(per_agent, shared)]
    return [
        ClipGroup([p for p in per_agent if id(p) not in critic], [p for p in shared if id(p) not in critic]),
        ClipGroup([p for p in per_agent if id(p) in critic], [p for p in shared if id(p) in critic]),
    ]


def clip_gradients(per_agent: list[torch.nn.Parameter], shared: list[torch.nn.Parameter], max_norm: float | None) -> torch.Tensor:
    """Clip the shared parameters' gradient norm, and each agent's separately, to ``max_norm``;
    returns the norm of the whole gradient before clipping (``train/grad_norm``)."""
    limit = max_norm if max_norm is not None else math.inf
    shared_norm = torch.nn.utils.clip_grad_norm_(shared, limit)  # a shared model: the one global clip
    grads = [p.grad for p in per_agent if p.grad is not None]
    if not grads:
        return shared_norm
    agent_sq = torch.stack([g.flatten(1).pow(2).sum(1) for g in grads]).sum(0)  # [A]: |grad of agent k|^2
    if math.isfinite(limit):
        # clip_grad_norm_'s factor, one per agent, so agent k's step never sees another's gradient.
        factor = (limit / (agent_sq.sqrt() + 1e-6)).clamp(max=1.0)
        for g in grads:
            g.mul_(factor.view(-1, *[1] * (g.dim() - 1)))
    return (agent_sq.sum() + shared_norm.pow(2)).sqrt()


def flat_kl_coefficients(value: float | torch.Tensor) -> torch.Tensor:
    """KL coefficients as they are kept and adapted: ``value`` (a number or a tensor of any shape)
    as a flat, detached float64 tensor on the CPU. float64 keeps the x1.5 / x0.5 steps exact."""
    return torch.as_tensor(value, dtype=torch.float64).detach().cpu().reshape(-1)


def kl_coefficients(value: float | torch.Tensor, n: int) -> torch.Tensor:
    """``[n]`` float64 KL coefficients (n = 1 for a shared model, n_agents otherwise) from a number
    or a checkpoint's tensor; one value (a config, or a checkpoint from before per-agent
    coefficients) is given to every agent."""
    coeff = flat_kl_coefficients(value)
    if coeff.numel() == 1:
        return coeff.expand(n).clone()
    if coeff.numel() != n:
        raise ValueError(f"{coeff.numel()} KL coefficients for a model that needs {n}")
    return coeff.clone()


def adapt_kl_coeff(coeff: torch.Tensor, kl: torch.Tensor, target: float) -> torch.Tensor:
    """Each coefficient x1.5 where its KL is above twice the target, x0.5 below half of it."""
    return torch.where(kl > 2.0 * target, coeff * 1.5, torch.where(kl < 0.5 * target, coeff * 0.5, coeff))


def update(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    batch: Batch,
    cfg: PPOConfig,
    kl_coeff: float | torch.Tensor,
    generator: torch.Generator | None,
    on_step: Callable[[torch.Tensor], None] | None = None,
    loss_fn: LossFn = ppo_loss,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Run ``cfg.epochs`` passes of minibatch SGD; returns (new kl_coeff, mean stats).

    ``kl_coeff``: ``[1]`` for the team or ``[A]`` per agent (a number counts as ``[1]``); the
    returned coefficients have the same shape. ``on_step(obs)`` is called with each minibatch's
    observations after its gradient step (dico's running SND estimate follows the networks).
    ``loss_fn``: ``ppo_loss``, or the bf16 / compiled form of it (``training.loss_fn``).
    """
    coeff = flat_kl_coefficients(kl_coeff)
    per_agent_kl = coeff.numel() > 1
    # A team coefficient enters the loss as a Python number (ppo_loss's scalar path); per-agent
    # ones as a float32 tensor on the batch's device.
    loss_coeff = coeff.to(batch.obs.device, torch.float32) if per_agent_kl else float(coeff[0])
    groups = clip_groups(model)
    n = len(batch)
    mb_size = min(cfg.minibatch_size, n)
    totals: dict[str, torch.Tensor] = {}
    kl_agents = torch.zeros((), device=batch.obs.device)
    steps = 0
    for _ in range(cfg.epochs):
        perm = torch.randperm(n, generator=generator, device="cpu").to(batch.obs.device)
        for start in range(0, n - mb_size + 1, mb_size):  # full minibatches only
            mb = batch.take(perm[start : start + mb_size])
            loss, stats = loss_fn(model, mb, cfg, loss_coeff)
            kl_agents = kl_agents + stats.pop("kl_agents").detach()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            norms = torch.stack([clip_gradients(g.per_agent, g.shared, cfg.max_grad_norm) for g in groups])
            stats["grad_norm"] = norms.pow(2).sum().sqrt()
            if not (torch.isfinite(loss) and torch.isfinite(stats["grad_norm"])):
                raise NonFiniteError(
                    f"training produced a non-finite loss ({loss.item():.3g}) or gradient; try a lower ppo.lr or ppo.max_grad_norm"
                )
            optimizer.step()
            if on_step is not None:
                on_step(mb.obs)
            for k, v in stats.items():
                totals[k] = totals.get(k, 0.0) + v.detach()
            steps += 1
    means = {k: float(v) / steps for k, v in totals.items()}
    means["kl_coeff"] = float(coeff.mean())
    # Each coefficient follows its own agent's KL; a team coefficient follows the minibatches' mean KL.
    kl = kl_agents.double().cpu() / steps if per_agent_kl else torch.tensor([means["kl"]], dtype=torch.float64)
    means["explained_variance"] = explained_variance(batch, model)
    return adapt_kl_coeff(coeff, kl, cfg.kl_target), means


@torch.no_grad()
def explained_variance(batch: Batch, model, max_samples: int = 8192) -> float:
    stride = max(1, len(batch) // max_samples)  # spread over the whole episode, not its start
    sample = batch.take(torch.arange(0, len(batch), stride, device=batch.obs.device))
    value = model(sample.obs)[2]
    var = sample.returns.var()
    return float(1 - (sample.returns - value).var() / var) if var > 0 else float("nan")
