"""``ppo.rollout_steps``: the batch from shorter rollouts of episodes that go on across iterations.

With T = ``ppo.rollout_steps`` each iteration runs T steps in ``ceil(batch_size / T)``
environments, so it waits for T simulator steps instead of a whole episode. An environment's
episode goes on in the next iteration (``Carry``), and each iteration's last step bootstraps from
the value of where the episode stands, unless the episode reaches its time limit there. Three
words name the spans of iterations:

- a round: the S = ``max_steps / T`` iterations in which every environment completes one episode;
  ``rollout/*`` is computed over a round's episodes where it ends (``Collection.episodes``);
- a segment: the K = ``ppo.segment_episodes`` rounds between two seeded resets. Its first
  iteration starts from the reset, its last ends every episode;
- the warm-up (``staggered_start``): from the segment's reset the policy runs, untrained and
  uncounted, until environment e's episode is ``(e mod S) * T`` steps old, so that every
  iteration holds early and late steps of episodes, as a whole-episode batch does.

Resume stays exact without saving the simulator: the checkpoint holds, for each collection since
the segment's reset, its seed, the policy's weights and the scenario parameters
(``SegmentState``), and a resume collects them again, discarding the data, so that every episode
stands where it stood.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import torch

from hetmarl.config import Config
from hetmarl.envs import TeamEnv
from hetmarl.ppo import Carry, EpisodeStats, collect_rollout
from hetmarl.ppo import distributions as D
from hetmarl.training.collector import Collection
from hetmarl.training.sizing import steps_per_iteration


@dataclass
class SegmentRecord:
    """One collection since the segment's seeded reset: enough to collect it again."""

    seed: int
    weights: dict[str, torch.Tensor]
    """The policy's weights as it collected, on the CPU."""
    overrides: dict[str, Any]
    """The scenario parameters set on the env (``TeamEnv.scenario_overrides``), e.g. by a curriculum."""

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "weights": self.weights, "overrides": self.overrides}

    @staticmethod
    def from_dict(data: dict[str, Any]) -> SegmentRecord:
        return SegmentRecord(int(data["seed"]), dict(data["weights"]), dict(data["overrides"]))


@dataclass
class SegmentState:
    """The segment collector's part of a checkpoint."""

    since_reset: list[SegmentRecord]
    """Every collection since the segment's seeded reset; empty when the last one ended every episode."""

    def to_dict(self) -> dict[str, Any]:
        return {"since_reset": [r.to_dict() for r in self.since_reset]}

    @staticmethod
    def from_dict(data: dict[str, Any]) -> SegmentState:
        return SegmentState([SegmentRecord.from_dict(r) for r in data.get("since_reset", [])])


class SegmentCollector:
    """T steps per environment per iteration, episodes going on across the iterations of a segment."""

    def __init__(self, cfg: Config, env: TeamEnv):
        self.env = env
        self.steps = steps_per_iteration(cfg)
        self.limit = cfg.env.episode_steps
        self.round = self.limit // self.steps
        """Iterations in which every environment completes one episode."""
        self.segment = cfg.ppo.segment_episodes * self.round
        """Iterations between two seeded resets."""
        self.carry: Carry | None = None
        self.since_reset: list[SegmentRecord] = []
        self.round_episodes: list[EpisodeStats] = []

    def collect(self, model: torch.nn.Module, sampler: torch.Generator, seed: int) -> Collection:
        position = len(self.since_reset)  # this iteration's place in its segment
        continues = position + 1 < self.segment
        weights = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()} if continues else {}
        record = SegmentRecord(seed, weights, dict(self.env.scenario_overrides))
        if position == 0 and self.segment > 1 and self.round > 1:
            self.carry = staggered_start(self.env, model, self.steps, self.round, sampler)
        rollout, episodes, self.carry = collect_rollout(self.env, model, self.steps, sampler, False, self.carry, self.limit, continues)
        self.since_reset = [*self.since_reset, record] if continues else []
        self.round_episodes.append(episodes)
        if (position + 1) % self.round:
            return Collection(rollout, None)
        ended, self.round_episodes = EpisodeStats.concat(self.round_episodes), []
        return Collection(rollout, ended)

    def state_dict(self) -> dict[str, Any]:
        return SegmentState(self.since_reset).to_dict()

    def load_state_dict(self, state: dict[str, Any], model: torch.nn.Module) -> None:
        """Collect again, from the segment's seeded reset, each collection ``state`` records, with
        its seed, weights and scenario parameters, so that every episode stands where it stood."""
        policy = copy.deepcopy(model).eval()
        sampler = torch.Generator(device=self.env.device)
        self.carry, self.since_reset, self.round_episodes = None, [], []
        for record in SegmentState.from_dict(state).since_reset:
            policy.load_state_dict(record.weights)
            self.env.seed(record.seed)
            sampler.manual_seed(record.seed)
            for name, value in record.overrides.items():
                self.env.set_scenario_param(name, value)
            self.collect(policy, sampler, record.seed)


@torch.no_grad()
def staggered_start(env: TeamEnv, model: torch.nn.Module, steps: int, rollouts: int, generator: torch.Generator | None) -> Carry:
    """The start of a segment whose episodes last ``rollouts`` rollouts of ``steps`` steps, the
    episodes spread over them: env e's episode is ``(e % rollouts) * steps`` steps old, so that
    every rollout holds every phase of an episode (from the same reset, all envs would be at the
    same step of their episodes in each rollout, and each update would see one phase only).

    The ages are reached by running the policy from a reset, each env starting its episode (a
    restart in place) its age before the end; these warm-up steps are simulated, not trained on.
    A termination during them restarts the env without moving its time limit, and the restarted
    episode is counted only if it terminates (``Carry.ep_whole``)."""
    age = (torch.arange(env.num_envs, device=env.device) % rollouts) * steps
    warmup = int(age.max())
    starts_at = warmup - age  # the warm-up step where each env begins its episode
    c = Carry.start(env, env.reset())
    for t in range(warmup + 1):
        starting = (starts_at == t).nonzero().flatten().tolist() if t > 0 else []
        if starting:  # (at t = 0 the reset above began them)
            c.restart(env, starting, whole=True)
        if t == warmup:
            break
        mean, log_std, _ = model(c.obs)
        c.obs, reward, terminated, success, extras = env.step(D.executed(model, D.sample(mean, log_std, generator)))
        c.add_step(reward, success, extras)
        if terminated.any():
            c.restart(env, terminated.nonzero().flatten().tolist(), whole=False)
    return c
