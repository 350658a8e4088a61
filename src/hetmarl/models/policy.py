"""Actor-critic families, all built from the agent-dimension layer.

| name        | parameters | communication | critic                          |
|-------------|------------|---------------|---------------------------------|
| gppo        | shared     | GNN           | local                           |
| hetgppo     | per agent  | GNN           | local                           |
| ippo        | shared     | none          | local                           |
| gppo-index  | shared     | GNN           | local; one-hot agent index in the encoder input (explicit typing, §6.1) |
| mappo       | shared     | none          | central: all agents' observations |
| dico        | shared + per-agent deviations | GNN | local, of the shared network's form |

A local critic values agent i from what agent i's policy sees. With ``model.critic=separate`` it
is a network of its own, an encoder and GNN of the policy's architecture with their own
parameters (per agent where the policy's are); with ``shared`` its head reads the policy's h_i.

``dico`` (models/dico.py) adds to a gppo network per-agent networks of the same architecture whose
mean deviations are scaled so that the team's SND equals ``model.snd_target``.

The policy is a Gaussian over actions before a tanh squash (``model.distribution``,
``ActorCritic.executed``): ``mean`` and ``log_std`` are that Gaussian's.

Every network sees an observation without its absolute position ``obs[pos_slice]`` (that enters
through the relative edge features), so the team's output is invariant to translations, unless
the environment appends a copy of the position to the node features (``env.pos_node_feature``,
on for give_way as in the paper): then only the messages are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import torch
from torch import nn

from hetmarl.config import ModelConfig, check_choice
from hetmarl.errors import HetmarlError
from hetmarl.models.dico import ESTIMATE_OBSERVATIONS, Deviations
from hetmarl.models.diversity import SND_BASES
from hetmarl.models.gnn import AGGREGATIONS, NEIGHBOURS, MessagePassing
from hetmarl.models.layers import ACTIVATIONS, AgentLinear, AgentMLP
from hetmarl.models.value_scale import ValueScale

LOG_STD_MIN, LOG_STD_MAX = -5.0, 1.0
DISTRIBUTIONS = ("tanh_normal", "squashed_mean")
"""``model.distribution``: where the tanh that bounds an action sits (see ``ActorCritic.executed``)."""
CRITICS = ("separate", "shared")
"""``model.critic``: whether the local critic has an encoder and GNN of its own."""


@dataclass(frozen=True)
class Family:
    shared: bool
    comm: bool
    index: bool = False
    central_critic: bool = False
    deviations: bool = False
    """DiCo: the network is shared, and per-agent networks add scaled mean deviations to it."""


MODELS: dict[str, Family] = {
    "gppo": Family(shared=True, comm=True),
    "hetgppo": Family(shared=False, comm=True),
    "ippo": Family(shared=True, comm=False),
    "gppo-index": Family(shared=True, comm=True, index=True),
    "mappo": Family(shared=True, comm=False, central_critic=True),
    "dico": Family(shared=False, comm=True, deviations=True),
}


def check_model_config(cfg: ModelConfig) -> None:
    """The names this package owns: model family, activation, aggregation and neighbour form."""
    check_choice("model.name", cfg.name, tuple(MODELS))
    check_choice("model.activation", cfg.activation, tuple(ACTIVATIONS))
    check_choice("model.aggregation", cfg.aggregation, AGGREGATIONS)
    check_choice("model.neighbours", cfg.neighbours, NEIGHBOURS)
    check_choice("model.snd_on", cfg.snd_on, SND_BASES)
    check_choice("model.distribution", cfg.distribution, DISTRIBUTIONS)
    check_choice("model.critic", cfg.critic, CRITICS)
    if cfg.snd_on == "executed" and cfg.distribution != "squashed_mean":
        raise HetmarlError(
            "model.snd_on=executed measures the clamped Gaussians of model.distribution=squashed_mean; "
            f"with {cfg.distribution} use policy or world, or set model.distribution=squashed_mean"
        )


class ActorCritic(nn.Module):
    """obs ``[..., A, obs_dim]`` -> (action mean, action log-std ``[..., A, act_dim]``, value ``[..., A]``)."""

    keep: torch.Tensor  # buffers, declared for the type checker
    agent_index: torch.Tensor

    def __init__(
        self,
        cfg: ModelConfig,
        n_agents: int,
        obs_dim: int,
        act_dim: int,
        pos_slice: slice,
        vel_slice: slice,
        comm_range: float | None,
        world_actions: list[list[bool]] | None = None,
    ):
        """``world_actions`` (``[A][act_dim]``, ``TeamEnv.world_actions``): which action dimensions
        reach the world, for dico's ``model.snd_on``; None: all of them."""
        super().__init__()
        self.family = MODELS[cfg.name]
        self.mean_is_squashed = cfg.distribution == "squashed_mean"
        self.n_agents, self.obs_dim, self.act_dim = n_agents, obs_dim, act_dim
        self.pos_slice, self.vel_slice = pos_slice, vel_slice
        groups = 1 if self.family.shared or self.family.deviations else n_agents
        h, act = cfg.hidden, cfg.activation
        keep = [k for k in range(obs_dim) if not pos_slice.start <= k < pos_slice.stop]
        self.register_buffer("keep", torch.tensor(keep), persistent=False)
        self.register_buffer("agent_index", torch.eye(n_agents), persistent=False)
        enc_in = len(keep) + (n_agents if self.family.index else 0)
        self.encoder = AgentMLP(groups, n_agents, enc_in, h, h, cfg.encoder_layers, act)
        message_args = (cfg.message_layers, act, cfg.aggregation, comm_range, cfg.edge_layers, cfg.edge_hidden)
        neighbour_args = (cfg.neighbours, cfg.max_neighbours)
        self.gnn = MessagePassing(groups, n_agents, h, *message_args, *neighbour_args) if self.family.comm else None
        # The critic's own body: the same architecture as the policy's, with its own parameters.
        self.separate_critic = cfg.critic == "separate" and not self.family.central_critic
        if self.separate_critic:
            self.critic_encoder = AgentMLP(groups, n_agents, enc_in, h, h, cfg.encoder_layers, act)
            self.critic_gnn = MessagePassing(groups, n_agents, h, *message_args, *neighbour_args) if self.family.comm else None
        head_args = (cfg.head_layers + 1, act)
        self.policy_head = AgentMLP(groups, n_agents, h, h, 2 * act_dim, *head_args, activate_last=False, last_gain=cfg.policy_init_gain)
        with torch.no_grad():
            cast(AgentLinear, self.policy_head[-1]).bias[..., act_dim:] = math.log(cfg.init_std)
        if self.family.central_critic:
            # One critic reads the whole team's observation and values every agent.
            self.critic = AgentMLP(1, 1, n_agents * obs_dim, h, n_agents, cfg.head_layers + 1, act, activate_last=False, last_gain=1.0)
        else:
            self.value_head = AgentMLP(groups, n_agents, h, h, 1, cfg.head_layers + 1, act, activate_last=False, last_gain=1.0)
        self.deviations = Deviations(cfg, n_agents, len(keep), act_dim, comm_range, world_actions) if self.family.deviations else None
        self.value_scale = ValueScale() if cfg.value_norm else None

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mean, log_std, value = self.act(obs)
        return mean, log_std, self.value(obs) if value is None else value

    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """(mean, log-std, value): the policy, and the value only where it comes with the policy's
        pass (a value head on the policy's GNN). None where the critic is a network of its own:
        a rollout then values all its observations in one batched pass (``value``) afterwards."""
        nodes, hidden, mean, log_std = self.shared_policy(obs)
        if self.deviations is not None:
            # Onto the Gaussian's mean (after the tanh in squashed_mean), so the SND of the policy's
            # Gaussians is exactly r |Delta_i - Delta_j| (dico.py).
            mean = mean + self.deviations.scale() * self.deviations(nodes, obs[..., self.pos_slice], obs[..., self.vel_slice])
        if self.value_is_separate:
            return mean, log_std, None
        return mean, log_std, self.scaled(self.value_head(hidden).squeeze(-1))

    @property
    def value_is_separate(self) -> bool:
        """Whether the critic reads nothing of the policy's pass (``model.critic=separate``, mappo)."""
        return self.separate_critic or self.family.central_critic

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """The critic's value ``[..., A]`` of ``obs``."""
        if self.family.central_critic:
            return self.scaled(self.critic(obs.flatten(-2).unsqueeze(-2)).squeeze(-2))
        if self.separate_critic:
            return self.scaled(self.value_head(self.body(obs, self.critic_encoder, self.critic_gnn)[1]).squeeze(-1))
        return self.scaled(self.value_head(self.body(obs, self.encoder, self.gnn)[1]).squeeze(-1))

    def scaled(self, value: torch.Tensor) -> torch.Tensor:
        """The critic's output in the returns' units (``model.value_norm``)."""
        return value if self.value_scale is None else self.value_scale(value)

    @property
    def value_unit(self) -> torch.Tensor | float:
        """The unit of the critic's loss: the returns' standard deviation (``model.value_norm``), else 1."""
        return 1.0 if self.value_scale is None else self.value_scale.std

    def fit_value_scale(self, returns: torch.Tensor) -> None:
        """Standardise the critic's targets by ``returns`` (one batch's) from now on; a no-op
        without ``model.value_norm``."""
        if self.value_scale is not None:
            head = self.critic if self.family.central_critic else self.value_head
            self.value_scale.fit(returns, cast(AgentLinear, head[-1]))

    def critic_parameters(self) -> list[nn.Parameter]:
        """The parameters that only the value loss trains: the critic's own network where it has
        one (``model.critic=separate``, mappo), none where the value head reads the policy's GNN."""
        if self.family.central_critic:
            return list(self.critic.parameters())
        if not self.separate_critic:
            return []
        modules = [self.critic_encoder, self.value_head] + ([self.critic_gnn] if self.critic_gnn is not None else [])
        return [p for m in modules for p in m.parameters()]

    def body(self, obs: torch.Tensor, encoder: nn.Module, gnn: nn.Module | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(node features, hidden ``[..., A, hidden]``): an encoder and GNN (the policy's or the
        critic's) applied to the observation without its absolute position."""
        nodes = obs.index_select(-1, self.keep)
        x = nodes
        if self.family.index:
            x = torch.cat([x, self.agent_index.expand(*obs.shape[:-1], self.n_agents)], dim=-1)
        hidden = encoder(x)
        if gnn is not None:
            hidden = gnn(hidden, obs[..., self.pos_slice], obs[..., self.vel_slice])
        return nodes, hidden

    def shared_policy(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(node features, hidden, mean, log-std) of the policy before dico's deviations."""
        nodes, hidden = self.body(obs, self.encoder, self.gnn)
        out = self.policy_head(hidden)
        mean = torch.tanh(out[..., : self.act_dim]) if self.mean_is_squashed else out[..., : self.act_dim]
        return nodes, hidden, mean, out[..., self.act_dim :].clamp(LOG_STD_MIN, LOG_STD_MAX)

    def executed(self, action: torch.Tensor) -> torch.Tensor:
        """A policy action (a sample of the Gaussian, or its mean) as the environment executes it,
        in [-1, 1] of each agent's range.

        ``tanh_normal``: the Gaussian is over pre-squash actions u and the environment executes
        tanh(u). The squash is a fixed bijection, so the log-probability ratio and the KL of u are
        those of the executed actions, and the mean's gradient never passes through a saturating
        tanh. ``squashed_mean``: the mean is already squashed and the environment clamps each
        sample; where the mean sits at its bound its gradient vanishes (tanh' near 0).
        """
        return action if self.mean_is_squashed else torch.tanh(action)

    def track_diversity(self, obs: torch.Tensor) -> None:
        """dico: soft-update the running SND estimate of the deviations from up to 512 team
        observations of ``obs [..., A, obs_dim]``. The other families keep no estimate."""
        if self.deviations is None:
            return
        flat = obs.reshape(-1, *obs.shape[-2:])[:ESTIMATE_OBSERVATIONS]
        shared = None
        if self.deviations.on == "executed":  # the executed actions depend on the shared mean and std too
            with torch.no_grad():
                _, _, mean, log_std = self.shared_policy(flat)
            shared = (mean, log_std.exp())
        self.deviations.track(flat.index_select(-1, self.keep), flat[..., self.pos_slice], flat[..., self.vel_slice], shared)


def build_model(cfg: ModelConfig, env) -> ActorCritic:
    """The model for ``env`` (anything with n_agents, obs_dim, act_dim, pos/vel slices, cfg.comm_range)."""
    world = getattr(env, "world_actions", None)
    return ActorCritic(cfg, env.n_agents, env.obs_dim, env.act_dim, env.pos_slice, env.vel_slice, env.cfg.comm_range, world)
