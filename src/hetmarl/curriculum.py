"""Curricula: per-iteration callbacks that may change scenario parameters.

A callback has ``on_iteration_start(trainer, iteration)``, ``on_iteration_end(trainer,
iteration, metrics)`` and ``state_dict()/load_state_dict()`` (saved in checkpoints, so a resumed
run continues the curriculum where it was). ``trainer.env`` is the TeamEnv being trained on.
"""

from __future__ import annotations

from hetmarl.config import Config, check_choice
from hetmarl.errors import HetmarlError


class Callback:
    def on_iteration_start(self, trainer, iteration: int) -> None:
        pass

    def on_iteration_end(self, trainer, iteration: int, metrics: dict) -> None:
        pass

    def metrics(self) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class GiveWayCollisionCurriculum(Callback):
    """Paper appendix B: once the task is solved, start penalising collisions at the recesses.

    Solved means the mean per-episode positional reward (both agents' progress toward their
    goals) exceeds ``threshold``; then ``passage_collision_penalty`` is set to ``penalty``.
    """

    def __init__(self, threshold: float = 8.0, penalty: float = -0.1):
        self.threshold, self.penalty = threshold, penalty
        self.active = False

    def on_iteration_start(self, trainer, iteration: int) -> None:
        if self.active:
            trainer.env.set_scenario_param("passage_collision_penalty", self.penalty)

    def on_iteration_end(self, trainer, iteration: int, metrics: dict) -> None:
        if not self.active and metrics.get("rollout/pos_rew", float("-inf")) > self.threshold:
            self.active = True

    def metrics(self) -> dict[str, float]:
        return {"curriculum/passage_penalty_on": float(self.active)}

    def state_dict(self) -> dict:
        return {"active": self.active}

    def load_state_dict(self, state: dict) -> None:
        self.active = bool(state.get("active", False))


CURRICULA = {"none": None, "give_way_collision": GiveWayCollisionCurriculum}
"""``train.curriculum`` names and their callback; a scenario they need is in ``NEEDS_SCENARIO``."""
NEEDS_SCENARIO = {"give_way_collision": "give_way"}


def check_curriculum(cfg: Config) -> None:
    name = cfg.train.curriculum
    check_choice("train.curriculum", name, tuple(CURRICULA))
    needed = NEEDS_SCENARIO.get(name)
    if needed is not None and cfg.env.scenario != needed:
        raise HetmarlError(f"train.curriculum={name} needs scenario {needed}, not {cfg.env.scenario!r}")


def build_curriculum(name: str) -> list[Callback]:
    factory = CURRICULA[name]
    return [] if factory is None else [factory()]
