"""The PPO update of one iteration: clipped surrogate + adaptive KL penalty + value loss.

Losses are averaged over agents (as the reference implementation did), advantages are
standardised per agent over the whole batch, and the KL coefficient is adapted once per
iteration from the mean KL of its minibatches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from hetmarl.config import PPOConfig
from hetmarl.errors import NonFiniteError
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
        return Batch(*(getattr(self, k)[idx] for k in self.__dataclass_fields__))


def make_batch(rollout: Rollout, cfg: PPOConfig) -> Batch:
    adv, returns = gae(
        rollout.rewards,
        rollout.values,
        rollout.next_values,
        rollout.terminated,
        rollout.episode_end,
        cfg.gamma,
        cfg.gae_lambda,
    )
    flat = lambda x: x.flatten(0, 1)  # noqa: E731  [T, E, ...] -> [N, ...]
    adv = flat(adv)
    adv = (adv - adv.mean(0)) / (adv.std(0) + 1e-8)  # per agent
    return Batch(
        flat(rollout.obs), flat(rollout.actions), flat(rollout.log_probs), flat(rollout.means), flat(rollout.log_stds), adv, flat(returns)
    )


def ppo_loss(model: torch.nn.Module, mb: Batch, cfg: PPOConfig, kl_coeff: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    mean, log_std, value = model(mb.obs)
    log_prob = D.log_prob(mb.actions, mean, log_std)
    ratio = torch.exp(log_prob - mb.log_probs)
    surrogate = torch.min(ratio * mb.advantages, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * mb.advantages)
    policy_loss = -surrogate.mean()
    kl = D.kl_divergence(mb.means, mb.log_stds, mean, log_std).mean()
    value_loss = (value - mb.returns).pow(2).mean()
    entropy = D.entropy(log_std).mean()
    loss = policy_loss + kl_coeff * kl + cfg.vf_coeff * value_loss - cfg.entropy_coeff * entropy
    if cfg.mean_penalty > 0:
        # atanh undoes the model's squashing, so the penalty's gradient does not vanish where the
        # mean sits at its bound (clamped just short of +-1, where atanh is infinite).
        pre_squash = torch.atanh(mean.clamp(-1 + 1e-6, 1 - 1e-6))
        loss = loss + cfg.mean_penalty * pre_squash.pow(2).mean()
    with torch.no_grad():
        clip_frac = ((ratio - 1).abs() > cfg.clip).float().mean()
    stats = {"policy_loss": policy_loss, "value_loss": value_loss, "kl": kl, "entropy": entropy, "clip_frac": clip_frac}
    return loss, stats


def update(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    batch: Batch,
    cfg: PPOConfig,
    kl_coeff: float,
    generator: torch.Generator | None,
) -> tuple[float, dict[str, float]]:
    """Run ``cfg.epochs`` passes of minibatch SGD; returns (new kl_coeff, mean stats)."""
    n = len(batch)
    mb_size = min(cfg.minibatch_size, n)
    totals: dict[str, torch.Tensor] = {}
    steps = 0
    for _ in range(cfg.epochs):
        perm = torch.randperm(n, generator=generator, device="cpu").to(batch.obs.device)
        for start in range(0, n - mb_size + 1, mb_size):  # full minibatches only
            loss, stats = ppo_loss(model, batch.take(perm[start : start + mb_size]), cfg, kl_coeff)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            max_norm = cfg.max_grad_norm if cfg.max_grad_norm is not None else math.inf
            stats["grad_norm"] = torch.nn.utils.clip_grad_norm_(model.parameters(), max_norm)
            if not (torch.isfinite(loss) and torch.isfinite(stats["grad_norm"])):
                raise NonFiniteError(
                    f"training produced a non-finite loss ({loss.item():.3g}) or gradient; try a lower ppo.lr or ppo.max_grad_norm"
                )
            optimizer.step()
            for k, v in stats.items():
                totals[k] = totals.get(k, 0.0) + v.detach()
            steps += 1
    means = {k: float(v) / steps for k, v in totals.items()}
    means["kl_coeff"] = kl_coeff
    kl = means["kl"]
    if kl > 2.0 * cfg.kl_target:
        kl_coeff *= 1.5
    elif kl < 0.5 * cfg.kl_target:
        kl_coeff *= 0.5
    means["explained_variance"] = explained_variance(batch, model)
    return kl_coeff, means


@torch.no_grad()
def explained_variance(batch: Batch, model, max_samples: int = 8192) -> float:
    stride = max(1, len(batch) // max_samples)  # spread over the whole episode, not its start
    sample = batch.take(torch.arange(0, len(batch), stride, device=batch.obs.device))
    value = model(sample.obs)[2]
    var = sample.returns.var()
    return float(1 - (sample.returns - value).var() / var) if var > 0 else float("nan")
