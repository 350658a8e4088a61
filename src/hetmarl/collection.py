"""Collecting an iteration's batch, in this process or split over worker processes.

A VMAS step costs a fixed part (Python and small-op overhead: most of it up to a few hundred
environments) and a part that grows with the number of environments. With
``train.collect_workers`` = W > 1 the environments are cut into W shares; this process simulates
the first, and W - 1 worker processes (one core each) the others, all at once. They split the
growing part and pay the fixed one side by side, so the gain grows with the environments per
iteration and the cores (docs/performance.md has the measured figures). Each worker keeps
its own TeamEnv and its own episodes in progress (the ``Carry`` of ``ppo.rollout_steps``), and
receives the policy's weights every iteration, so every share acts with the policy being trained.
The trainer concatenates the shares along the environment dimension and learns from them as
from one batch.

Exactness: share w is seeded from (iteration seed, w) every iteration, as the single-process
batch is from the iteration seed (share 0 uses that very seed, so W = 1 is the collection it
always was). A run is therefore deterministic for a given W, and a resume replays it exactly.
W changes the numbers, as a different number of environments would; it is recorded in
config.yaml with the rest of the run.

Resuming inside a segment (``ppo.rollout_steps``): for each collection since the segment's seeded
reset the collector keeps the seed, the policy's weights and the scenario parameters it ran with
(``since_reset``, saved in every checkpoint). A resume collects those again (``replay``),
discarding the data, and every share's episodes stand exactly where they stood. So every
iteration is a resume point; resuming costs one collection per iteration replayed.

Collecting ahead (``train.collect_ahead``): every share is a worker's, and the batch of iteration
i + 1 is collected while iteration i's update runs, with the policy from before that update, so
that the simulation and the update use the cores at once; the batch is one update older than the
policy (``ppo.update.proximal`` corrects for that). A checkpoint also records the collection in
flight (``pending``), and a resume starts it again, so the run stays exact.

The worker processes, and what one share of a collection does, are ``hetmarl.collection_worker``'s.
"""

from __future__ import annotations

import copy
import math
from dataclasses import fields

import torch

from hetmarl.collection_worker import Worker, collect_share, raise_error, rollout_of
from hetmarl.config import Config
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.ppo import Carry, EpisodeStats, Rollout


def rollout_steps(cfg: Config) -> int:
    """Steps per environment per iteration: ``ppo.rollout_steps``, or one whole episode."""
    return cfg.ppo.rollout_steps or cfg.env.episode_steps


def num_envs_for(cfg: Config) -> int:
    """Environments that fill a batch (all shares together): ceil(batch_size / steps per iteration)."""
    return max(1, math.ceil(cfg.ppo.batch_size / rollout_steps(cfg)))


def segment_iterations(cfg: Config) -> int:
    """Iterations between seeded resets: ``ppo.segment_episodes`` episodes of ``max_steps /
    rollout_steps`` iterations each (1 with whole episodes)."""
    return cfg.ppo.segment_episodes * cfg.env.episode_steps // rollout_steps(cfg)


def iteration_shape(cfg: Config, iteration: int) -> tuple[int, int, bool, int]:
    """(steps, time limit, continues, stagger) of iteration ``iteration``'s collection: episodes go
    on across the iterations of a segment; its last iteration ends them all, and its first starts
    from a seeded reset, the episodes spread over the segment's rollouts."""
    steps, limit, segment = rollout_steps(cfg), cfg.env.episode_steps, segment_iterations(cfg)
    stagger = limit // steps if iteration % segment == 0 and segment > 1 else 0
    return steps, limit, (iteration + 1) % segment != 0, stagger


def update_threads_for(cfg: Config, cores: int) -> int:
    """``train.update_threads``, or the ``cores`` left to the update: all of them, or while workers
    collect ahead during the update, all but theirs."""
    if cfg.train.update_threads:
        return cfg.train.update_threads
    return max(1, cores - cfg.train.collect_workers) if cfg.train.collect_ahead else cores


def share_sizes(num_envs: int, workers: int) -> list[int]:
    """Environments per process: as even as possible, the larger shares first."""
    base, extra = divmod(num_envs, workers)
    return [base + (w < extra) for w in range(workers)]


def seed_hash(seed: int, offset: int) -> int:
    """``seed * 1_000_003 + offset`` modulo the prime 2**31 - 1: the multiplicative hash every
    derived seed (an iteration's, a share's) is taken from, a valid seed for torch and VMAS."""
    return (seed * 1_000_003 + offset) % (2**31 - 1)


def iteration_seed(seed: int, iteration: int) -> int:
    """The seed of iteration ``iteration`` of a run seeded ``seed``: the simulator and the sampler
    are seeded from it, so a resumed run replays that iteration exactly."""
    return seed_hash(seed, iteration)


def share_seed(seed: int, share: int) -> int:
    """The seed of share ``share`` in an iteration seeded ``seed``: the seed itself for share 0,
    else a number far from every iteration's seed (the share scaled by Knuth's multiplicative
    constant 2_654_435_761, a prime near 2**32 / golden ratio, before the hash)."""
    if share == 0:
        return seed
    return seed_hash(seed, share * 2_654_435_761)


def plan_shares(num_envs: int, workers: int, device: torch.device, ahead: bool = False) -> list[int]:
    """Each collecting process's number of environments, or one error line saying why W cannot be."""
    if ahead and device.type != "cpu":
        raise HetmarlError(
            f"train.collect_ahead=true collects in CPU worker processes, but the run is on {device.type}: "
            "use train.collect_ahead=false or train.device=cpu"
        )
    if workers > 1 and device.type != "cpu":
        raise HetmarlError(
            f"train.collect_workers={workers} splits the simulation over CPU processes, but the run is on {device.type}, "
            "where one process simulates every environment: use train.collect_workers=1 or train.device=cpu"
        )
    if workers > num_envs:
        raise HetmarlError(f"train.collect_workers={workers} is more processes than the batch's {num_envs} environments")
    return share_sizes(num_envs, workers)


class Collector:
    """The batch of each iteration, from ``env`` (this process's share) and the workers' shares.

    ``sizes``: the environments of each collecting process, this one's first (``plan_shares``);
    with one share no process is started and a collection is exactly ``collect_share`` on ``env``.
    ``ahead`` (``train.collect_ahead``): every share is a worker's, and each collection returns
    while the next one is already running (``collect``'s ``then``)."""

    def __init__(self, cfg: Config, env: TeamEnv, sizes: list[int], ahead: bool = False):
        self.env, self.sizes, self.ahead = env, sizes, ahead
        self.carry: Carry | None = None
        self.since_reset: list[dict] = []
        """What each collection since the segment's seeded reset was made with (its seed, the policy's
        weights, the scenario's parameters, its shape): enough to collect it again (``replay``)."""
        self.pending: dict | None = None  # collecting ahead: the collection in flight, kept in checkpoints
        self.lagged = False  # the last batch was collected ahead, by the policy from before the last update
        self._workers: list[Worker] = []
        remote = [w for w in range(len(sizes)) if ahead or w > 0]
        if remote:
            self._workers = [Worker(cfg, sizes[w], share_seed(cfg.train.seed, w)) for w in remote]
            try:
                for worker in self._workers:
                    worker.wait_ready()  # started together above, so their imports overlap
            except BaseException:
                self.close()
                raise

    def collect(
        self,
        model: torch.nn.Module,
        seed: int,
        sampler: torch.Generator,
        steps: int,
        limit: int,
        continues: bool,
        stagger: int,
        then: tuple[int, int, int, bool, int] | None = None,
    ) -> tuple[Rollout, EpisodeStats]:
        """Every share's rollout of this iteration (``seed`` already seeded ``env`` and ``sampler``),
        concatenated in share order. The workers run while this process collects its own share.
        Collecting ahead, it is the collection in flight (if none, it runs now), and ``then`` (the
        next iteration's seed, steps, limit, continues, stagger) starts the next with ``model`` as it is."""
        if self.ahead:
            self.lagged = self.pending is not None  # started before the last update
            if not self.lagged:
                self.start(_record(model, self.env, seed, steps, limit, continues, stagger))
            batch = self.finish()
            if then is not None:
                self.start(_record(model, self.env, *then))
            return batch
        record = _record(model if self._workers or continues else None, self.env, seed, steps, limit, continues, stagger)
        for w, worker in enumerate(self._workers, start=1):
            worker.send(_job(record, w))
        try:
            rollout, episodes, self.carry = collect_share(self.env, model, sampler, self.carry, steps, limit, continues, stagger)
        finally:  # every worker's reply is read, even after an error here, so none is left for the next call
            replies = [worker.reply() for worker in self._workers]
        self._remember(record)
        for reply in replies:
            raise_error(reply)
        return _joined([(rollout, episodes)] + [rollout_of(reply) for reply in replies])

    def start(self, record: dict) -> None:
        """Collecting ahead: send the collection ``record`` describes to every share's worker, and
        return while they run (a resume passes the checkpoint's ``pending`` here)."""
        for w, worker in enumerate(self._workers):
            worker.send(_job(record, w))
        self.pending = record

    def finish(self) -> tuple[Rollout, EpisodeStats]:
        """Collecting ahead: the batch of the collection in flight, once every worker has sent its share."""
        record, self.pending = self.pending, None
        replies = [worker.reply() for worker in self._workers]
        for reply in replies:
            raise_error(reply)
        self._remember(record)
        return _joined([rollout_of(reply) for reply in replies])

    def _remember(self, record: dict | None) -> None:
        if record is not None and record["continues"]:  # the episodes go on: a resume must first bring them back
            self.since_reset.append({k: v for k, v in record.items() if k != "continues"})
        else:  # every episode ended: the next collection starts from a seeded reset
            self.since_reset = []

    def replay(self, since_reset: list[dict], model: torch.nn.Module, pending: dict | None = None) -> list[EpisodeStats]:
        """Collect again, from the segment's seeded reset, what ``since_reset`` (a checkpoint's
        ``Collector.since_reset``) records, so that every share's episodes stand where they stood when
        it was saved; returns each collection's episodes. Seeds, weights and scenario parameters
        are those recorded, so the simulation is the one that ran (a resume inside a segment).
        ``pending``: the checkpoint's collection in flight (collecting ahead), started again after."""
        policy = copy.deepcopy(model).eval()
        sampler = torch.Generator(device=self.env.device)
        self.carry, self.since_reset, self.pending, found = None, [], None, []
        for record in since_reset:
            policy.load_state_dict(record["state"])
            self.env.seed(record["seed"])
            sampler.manual_seed(record["seed"])
            for name, value in record["overrides"].items():
                self.env.set_scenario_param(name, value)
            steps, limit, stagger = record["shape"]
            found.append(self.collect(policy, record["seed"], sampler, steps, limit, True, stagger)[1])
        if pending is not None:
            self.start(copy.deepcopy(pending))
        return found

    def close(self) -> None:
        for worker in self._workers:
            worker.close()
        self._workers = []


def _record(model: torch.nn.Module | None, env: TeamEnv, seed: int, steps: int, limit: int, continues: bool, stagger: int) -> dict:
    """A collection as a checkpoint keeps it: seed, weights (None: not needed), scenario parameters, shape, continues."""
    weights = {} if model is None else _weights(model)
    overrides = dict(env.scenario_overrides)
    return {"seed": seed, "state": weights, "overrides": overrides, "shape": [steps, limit, stagger], "continues": continues}


def _job(record: dict, share: int) -> dict:
    """The message that asks the worker of ``share`` for its part of the collection ``record``."""
    steps, limit, stagger = record["shape"]
    job = {"state": record["state"], "overrides": record["overrides"], "steps": steps, "limit": limit, "stagger": stagger}
    return job | {"continues": record["continues"], "seed": share_seed(record["seed"], share)}


def _joined(parts: list[tuple[Rollout, EpisodeStats]]) -> tuple[Rollout, EpisodeStats]:
    """The shares' rollouts as one, along the environment dimension, in share order."""
    if len(parts) == 1:
        return parts[0]
    joined = Rollout(**{f.name: torch.cat([getattr(r, f.name) for r, _ in parts], dim=1) for f in fields(Rollout)})
    return joined, EpisodeStats.concat([e for _, e in parts])


def _weights(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """A copy of the policy's weights as they are now, on the CPU (sent to workers, kept for replay)."""
    return {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
