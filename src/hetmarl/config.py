"""Typed configuration: every knob of a run, with a docstring each.

A run is fully described by one ``Config``. It is built in layers, later ones winning:

    dataclass defaults -> preset (fast | paper) -> scenario paper defaults
    -> YAML file (--config) -> ``key=value`` overrides (--set) -> CLI flags

``hetmarl.presets.resolve_config`` does that layering. ``Config.validate`` checks every value that
needs no registry, raising ``HetmarlError`` with the bad key, the bad value and what would be
valid; names that a registry owns (model family, activation, curriculum, scenario) are checked
where that registry lives (``presets.check_config`` runs them all). Reading a config from text
(YAML files, ``key=value`` overrides, dotted keys) is ``hetmarl.config_text``. This module is the
ground floor: it imports nothing of hetmarl but its errors.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from hetmarl.errors import HetmarlError

TIME_LIMITS = ("terminal", "bootstrap")
"""What ``ppo.time_limit`` may say an episode's time limit is to its return."""

DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("fp32", "bf16", "auto")
"""``train.precision``: of the update's forward pass; auto is bf16 where the hardware has it."""


@dataclass
class EnvConfig:
    scenario: str = "het_mass"
    """VMAS scenario name (``hetmarl scenarios`` lists the built-in ones; any VMAS name works)."""
    kwargs: dict = field(default_factory=dict)
    """Scenario keyword arguments, applied on top of the scenario's paper defaults."""
    max_steps: int | None = None
    """Episode length (a time limit; ``ppo.time_limit`` says what it is to the return). None: the scenario's default."""
    obs_noise: float | None = None
    """Training observation noise: U(-sigma, sigma) added to every observation component.
    None: the scenario's default (0 for most)."""
    vel_noise: float = 0.0
    """Extra U(-sigma, sigma) noise on the velocity features only (a robot's velocity estimates)."""
    comm_range: float | None = None
    """Communication range: agents farther apart exchange no messages. None: unlimited."""
    pos_slice: list | None = None
    """[start, stop) of the absolute position in an agent's observation. None: declared layout."""
    vel_slice: list | None = None
    """[start, stop) of the absolute velocity in an agent's observation. None: declared layout."""
    pos_node_feature: bool | None = None
    """Append a copy of the absolute position to the node features, with its own observation
    noise, as the paper's give_way observed it; translation invariance then holds for the edges
    only. None: the scenario's default (on for give_way, off elsewhere)."""

    @property
    def episode_steps(self) -> int:
        """``max_steps`` of a resolved config (``presets.resolve_config`` fills it from the scenario)."""
        if self.max_steps is None:
            raise HetmarlError("env.max_steps is not resolved; build the config with hetmarl.presets.resolve_config")
        return self.max_steps


@dataclass
class ModelConfig:
    name: str = "hetgppo"
    """Model family: gppo, hetgppo, ippo, gppo-index, mappo, dico (see ``hetmarl.models``)."""
    hidden: int = 128
    """Width of every hidden layer (the authors' 128; their per-layer widths ranged 32-128)."""
    encoder_layers: int = 1
    """Layers of the observation encoder (observation -> z_i)."""
    message_layers: int = 1
    """Layers of the message network phi(z_j || eps(e_ij)); with 1 (linear) the sum over
    neighbours is taken first, which is exact and cheaper."""
    edge_layers: int = 1
    """Layers of the nonlinear encoder eps of the 5 edge features (authors'); 0: raw into phi."""
    edge_hidden: int = 32
    """Width of the edge encoder (the authors')."""
    head_layers: int = 1
    """Hidden layers of each decoder (policy and value) after the GNN."""
    activation: str = "relu"
    """Activation function: relu (the authors'), tanh, elu or silu."""
    aggregation: str = "sum"
    """How messages from the neighbourhood are combined: sum or mean."""
    neighbours: str = "auto"
    """dense (every agent a candidate sender, masked by range: cost ~ n_agents²), sparse (each
    receiver's ``max_neighbours`` nearest in range: ~ n_agents x K) or auto (sparse from 16 agents
    with ``env.comm_range``)."""
    max_neighbours: int = 8
    """The sparse form's K: at most this many messages per receiver, from its nearest in range."""
    init_std: float = 1.0
    """Initial std of the policy's Gaussian, in units of each agent's action range (before the
    squash with tanh_normal; 1.0 explores all of the range)."""
    policy_init_gain: float = 0.577
    """Gain of the orthogonal init of the policy's output layer. 1/sqrt(3), the spread of
    PyTorch's default Linear init, gives an initial policy whose mean varies with the state; 0.01
    (a usual PPO choice) starts every state at the same action, and GPPO then stays deadlocked on
    give_way (docs/give_way_plateau.md). A run whose config.yaml predates the key trained with 0.01."""
    distribution: str = "tanh_normal"
    """The policy's action distribution: ``tanh_normal``, a Gaussian over pre-squash actions
    whose sample the environment executes as its tanh (BenchMARL's); or ``squashed_mean``, a
    Gaussian around the tanh of the mean, clamped to the action range. A run whose config.yaml
    predates the key trained with ``squashed_mean``."""
    critic: str = "separate"
    """``separate``: the critic is a network of its own, with its own encoder and GNN of the
    policy's architecture, and its gradient is clipped apart from the policy's; ``shared``: the
    value head reads the policy's GNN output, so the value loss trains the layers the policy acts
    through. mappo's central critic is always separate. A run whose config.yaml predates the key
    trained with ``shared``."""
    value_norm: bool = True
    """The critic predicts returns standardised by the latest batch's mean and std (PopArt), so
    that its loss (and, with ``critic=shared``, its share of the gradient through the policy's
    layers) does not grow with the reward scale. A run whose config.yaml predates the key trained without it."""
    snd_target: float = -1.0
    """``dico`` only: the team's SND (mean pairwise W2 distance of the agents' action
    distributions) that DiCo holds, in normalised action units (those of ``hetero/snd``). 0: a
    homogeneous team; negative: unconstrained."""
    snd_tau: float = 0.01
    """``dico`` only: weight of each new measurement in the running SND estimate, one soft update
    per gradient step (the authors' 0.01 suits hundreds of steps an iteration; with the fast
    preset's few dozen, 0.1 keeps up)."""
    snd_on: str = "policy"
    """``dico`` only: the SND that ``snd_target`` holds (``models.diversity.SND_BASES``): ``policy``, on
    the policy's Gaussians over every action dimension (the authors'); ``world``, on the dimensions
    that reach the world; ``executed``, on the actions the environment executes there (clamped)."""


@dataclass
class PPOConfig:
    batch_size: int = 60_000
    """Environment steps collected per iteration (rounded up to whole rollouts)."""
    rollout_steps: int | None = None
    """Steps per environment per iteration, a divisor of ``env.max_steps``; episodes go on across
    iterations (``training.segments``). None: one whole episode."""
    segment_episodes: int = 1
    """With ``rollout_steps``: episodes per env between two seeded resets (each with a warm-up)."""
    minibatch_size: int = 4_096
    """Environment steps per gradient step (each holds every agent's sample)."""
    epochs: int = 40
    """Passes over the batch per iteration (RLlib's num_sgd_iter)."""
    lr: float = 5e-5
    """Adam learning rate."""
    clip: float = 0.2
    """PPO ratio clipping epsilon."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.9
    """GAE lambda."""
    time_limit: str = "terminal"
    """What reaching ``env.max_steps`` is to the return: ``terminal``, it ends there (no value
    after it; the paper's finite-horizon return, as the authors' RLlib runs and BenchMARL count it),
    or ``bootstrap``, the critic's value of the final observation stands for the rest. A cut where
    the episode goes on in the next iteration (``rollout_steps``) always bootstraps."""
    entropy_coeff: float = 0.0
    """Entropy bonus coefficient."""
    mean_penalty: float = 0.0
    """Penalty on the squared pre-squash action mean, against a tanh mean stuck at its bounds
    (docs/give_way_plateau.md); 0: off."""
    kl_coeff: float = 0.01
    """Initial coefficient of the KL penalty, adapted toward ``kl_target`` after each iteration."""
    kl_target: float = 0.01
    """KL target: the coefficient is x1.5 above 2x target and x0.5 below half of it."""
    vf_coeff: float = 1.0
    """Value-loss coefficient."""
    max_grad_norm: float | None = 1.0
    """Gradient-norm clipping threshold. None: no clipping."""


@dataclass
class TrainConfig:
    iterations: int = 100
    """Training iterations (one batch collected and learned from per iteration)."""
    seed: int = 0
    """Seed of everything: simulator, action sampling, minibatch order, initial weights."""
    device: str = "auto"
    """auto (cuda when present), cpu or cuda. Simulation and learning share the device."""
    threads: int = 1
    """torch CPU threads while collecting (1 is fastest: simulator steps are many small ops)."""
    update_threads: int | None = None
    """torch CPU threads for the PPO update. None: every usable core, recorded in config.yaml when
    the run starts (it changes summation order, so a resume keeps it). Sweeps use 1 per run."""
    precision: str = "auto"
    """The update's forward pass: fp32, bf16 (autocast; loss, gradients and Adam's state stay
    float32) or auto: bf16 where the hardware computes it natively (CUDA, or a CPU with AVX-512
    BF16 or AMX), fp32 elsewhere, resolved and recorded in config.yaml when the run starts."""
    compile: bool = False
    """torch.compile the update's minibatch loss (compiled when the run starts; on CPU it needs a C++ compiler)."""
    checkpoint_every: int = 10
    """Write a checkpoint every N iterations (and always at the end)."""
    keep_checkpoints: int = 3
    """How many recent checkpoints to keep (the best one is kept in addition)."""
    checkpoint_seconds: float = 60.0
    """Also checkpoint once this many seconds passed since the last one (a kill loses at most that); 0: off."""
    curriculum: str = "none"
    """Per-iteration curriculum: none, or give_way_collision (paper appendix B)."""
    wandb: str | None = None
    """Weights & Biases project to also log the metrics to (the ``wandb`` extra); offline, for a
    later ``wandb sync``, without a network. None: off."""
    snd_every: int = 0
    """Log ``hetero/snd`` (docs/heterogeneity.md) every N iterations, on up to 2 000 of the
    iteration's observations (a forward pass per agent); 0: off."""
    stop_at_success: float | None = None
    """Stop, with a checkpoint, once the training success rate of each of the last 3 iterations
    where episodes ended is at least this; only for scenarios with a success signal. None: train
    every iteration."""


@dataclass
class Config:
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    preset: str = "fast"
    """Name of the preset the run started from (fast or paper); recorded for the report."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def validate(self) -> Config:
        """Check every value that needs no registry; raise HetmarlError naming the first bad one."""
        e, m, p, t = self.env, self.model, self.ppo, self.train
        check_choice("train.device", t.device, DEVICES)
        check_choice("train.precision", t.precision, PRECISIONS)
        if not isinstance(t.compile, bool):
            raise HetmarlError(f"train.compile must be true or false, got {t.compile!r}")
        if not isinstance(e.kwargs, dict):
            raise HetmarlError(f"env.kwargs must be a mapping, got {e.kwargs!r}")
        if "obs_noise" in e.kwargs:
            raise HetmarlError(
                "env.kwargs.obs_noise is not used: set env.obs_noise, which hetmarl applies "
                "itself so that the noise also reaches the message edge features"
            )
        _positive_int("env.max_steps", e.max_steps, allow_none=True)
        _non_negative("env.obs_noise", e.obs_noise, allow_none=True)
        _non_negative("env.comm_range", e.comm_range, allow_none=True)
        _non_negative("env.vel_noise", e.vel_noise)
        for key in ("pos_slice", "vel_slice"):
            value = getattr(e, key)
            if value is not None and not (
                isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) for v in value) and 0 <= value[0] < value[1]
            ):
                raise HetmarlError(f"env.{key} must be [start, stop) with 0 <= start < stop, got {value!r}")
        for key in ("hidden", "encoder_layers", "message_layers", "edge_hidden", "max_neighbours"):
            _positive_int(f"model.{key}", getattr(m, key))
        _non_negative_int("model.head_layers", m.head_layers)
        _non_negative_int("model.edge_layers", m.edge_layers)
        _in_open_unit("model.init_std", m.init_std, upper=math.inf)
        _in_open_unit("model.policy_init_gain", m.policy_init_gain, upper=math.inf)
        if not math.isfinite(m.snd_target):
            raise HetmarlError(f"model.snd_target={m.snd_target!r} is out of range; it must be a finite number (negative: unconstrained)")
        _in_open_unit("model.snd_tau", m.snd_tau, upper=1.0)
        _positive_int("ppo.batch_size", p.batch_size)
        _positive_int("ppo.minibatch_size", p.minibatch_size)
        _positive_int("ppo.rollout_steps", p.rollout_steps, allow_none=True)
        _positive_int("ppo.segment_episodes", p.segment_episodes)
        if p.segment_episodes > 1 and p.rollout_steps is None:
            raise HetmarlError(f"ppo.segment_episodes={p.segment_episodes} needs ppo.rollout_steps (whole episodes start from resets)")
        if p.rollout_steps is not None and e.max_steps is not None and e.max_steps % p.rollout_steps:
            some = ", ".join([str(d) for d in range(1, e.max_steps) if e.max_steps % d == 0][-4:])
            raise HetmarlError(f"ppo.rollout_steps={p.rollout_steps} does not divide env.max_steps={e.max_steps}; e.g. {some}, or unset it")
        _positive_int("ppo.epochs", p.epochs)
        _in_open_unit("ppo.clip", p.clip, upper=math.inf)
        _in_unit("ppo.gamma", p.gamma)
        _in_unit("ppo.gae_lambda", p.gae_lambda)
        check_choice("ppo.time_limit", p.time_limit, TIME_LIMITS)
        _in_open_unit("ppo.lr", p.lr, upper=1.0)
        for key in ("entropy_coeff", "kl_coeff", "vf_coeff", "mean_penalty"):
            _non_negative(f"ppo.{key}", getattr(p, key))
        _in_open_unit("ppo.kl_target", p.kl_target, upper=math.inf)
        if p.max_grad_norm is not None:
            _in_open_unit("ppo.max_grad_norm", p.max_grad_norm, upper=math.inf)
        _positive_int("train.iterations", t.iterations)
        _non_negative_int("train.seed", t.seed)
        _positive_int("train.threads", t.threads)
        _positive_int("train.update_threads", t.update_threads, allow_none=True)
        _positive_int("train.checkpoint_every", t.checkpoint_every)
        _positive_int("train.keep_checkpoints", t.keep_checkpoints)
        _non_negative("train.checkpoint_seconds", t.checkpoint_seconds)
        _non_negative_int("train.snd_every", t.snd_every)
        if t.stop_at_success is not None and (isinstance(t.stop_at_success, bool) or not isinstance(t.stop_at_success, (int, float))):
            raise HetmarlError(f"train.stop_at_success={t.stop_at_success!r} is not valid; it must be a success rate in [0, 1], or null")
        if t.stop_at_success is not None:
            _in_unit("train.stop_at_success", t.stop_at_success)
        if t.wandb is not None and (not t.wandb.strip() or any(c in t.wandb for c in "/\\#?%:")):
            raise HetmarlError(f"train.wandb={t.wandb!r} is not a W&B project name: it must be non-empty, without / \\ # ? % :")
        return self


# --------------------------------------------------------------------------- checks
def check_choice(key: str, value: Any, valid: tuple) -> None:
    """One line naming the bad value and the valid ones (each registry checks its names with it)."""
    if value not in valid:
        raise HetmarlError(f"{key}={value!r} is not valid; choose one of: {', '.join(map(str, valid))}")


def _positive_int(key: str, value: Any, allow_none: bool = False) -> None:
    if not (value is None and allow_none) and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
        raise HetmarlError(f"{key}={value!r} is out of range; it must be an integer >= 1")


def _non_negative_int(key: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise HetmarlError(f"{key}={value!r} is out of range; it must be an integer >= 0")


def _non_negative(key: str, value: Any, allow_none: bool = False) -> None:
    if not (value is None and allow_none) and (not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0):
        raise HetmarlError(f"{key}={value!r} is out of range; it must be a number >= 0")


def _in_unit(key: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise HetmarlError(f"{key}={value!r} is out of range; it must lie in [0, 1]")


def _in_open_unit(key: str, value: float, upper: float) -> None:
    if not (0.0 < value <= upper) or math.isnan(value):
        bound = "a positive number" if upper == math.inf else f"in (0, {upper}]"
        raise HetmarlError(f"{key}={value!r} is out of range; it must be {bound}")
