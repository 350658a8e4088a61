"""Training progress in frames and gradient steps, to compare with the paper's iterations.

"Iteration" means different amounts of training in different setups: the paper's give_way
iteration was one 30 000-frame batch with 25 passes of 2 048-frame minibatches, its passage
iterations 60 000 frames with 40 passes of 4 096; hetmarl's ``fast`` preset uses other sizes.
Reports therefore convert every iteration count into frames (env-steps collected) and gradient
steps (minibatch updates), for the run and for the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

from hetmarl.config import Config


@dataclass(frozen=True)
class Budget:
    """What one training iteration costs."""

    frames: int
    """Env-steps collected per iteration."""
    gradient_steps: float
    """Minibatch updates per iteration (approximate for the paper: RLlib's rounding is not recorded)."""
    minibatch: int
    epochs: int
    source: str = ""

    def frames_at(self, iterations: float) -> float:
        return iterations * self.frames

    def steps_at(self, iterations: float) -> float:
        return iterations * self.gradient_steps


def run_budget(cfg: Config) -> Budget:
    """A run's own budget, computed the way ``training/trainer.py`` and ``ppo/update.py`` spend it.

    Frames: whole episodes, ``ceil(batch_size / max_steps)`` environments x ``max_steps``.
    Gradient steps: ``epochs`` passes of full minibatches only (``update`` drops the remainder),
    i.e. ``floor(frames / min(minibatch, frames))`` per pass.
    """
    from hetmarl.training.sizing import num_envs_for

    frames = num_envs_for(cfg) * cfg.env.episode_steps
    minibatch = min(cfg.ppo.minibatch_size, frames)
    return Budget(frames, cfg.ppo.epochs * (frames // minibatch), minibatch, cfg.ppo.epochs, f"{cfg.preset} preset")


def _paper(frames: int, minibatch: int, epochs: int, source: str) -> Budget:
    return Budget(frames, frames / minibatch * epochs, minibatch, epochs, source)


# The paper's iteration per scenario (docs: the project notes on the paper's settings, appendix A).
PAPER_BUDGETS = {
    "het_mass": _paper(60_000, 4_096, 40, "appendix A; the authors' het_test script is not public"),
    "give_way": _paper(30_000, 2_048, 25, "the authors' Fig. 4 give_way script"),
    "give_way_paper": _paper(30_000, 2_048, 25, "the authors' Fig. 4 give_way script"),
    "joint_passage_size": _paper(60_000, 4_096, 40, "the authors' joint_size script, as appendix A"),
    "joint_passage": _paper(60_000, 4_096, 40, "the authors' joint_passage script, as appendix A"),
}


def paper_budget(scenario: str) -> Budget:
    return PAPER_BUDGETS.get(scenario, _paper(60_000, 4_096, 40, "appendix A"))


def count(n: float) -> str:
    """Readable counts: '0.6 M', '1.2 M', '60 M' from 100 000 up, else with a space per thousand ('1 600')."""
    if n >= 1e5:
        return f"{n / 1e6:.2g} M" if n < 1e7 else f"{n / 1e6:.0f} M"
    return f"{n:,.0f}".replace(",", " ")


def at_iteration(iteration: float, budget: Budget) -> str:
    """'iteration 40 = 1.2 M frames, 1 600 gradient steps'."""
    return f"iteration {iteration:g} = {count(budget.frames_at(iteration))} frames, {count(budget.steps_at(iteration))} gradient steps"


def over(iterations: float, budget: Budget, approx: bool = False) -> str:
    """'300 iterations = 9 M frames, ~0.11 M gradient steps'."""
    steps = f"{'~' * approx}{count(budget.steps_at(iterations))}"
    return f"{iterations:g} iterations = {count(budget.frames_at(iterations))} frames, {steps} gradient steps"


def describe(budget: Budget, approx: bool = False) -> str:
    """'30 000 frames and 40 gradient steps (8 passes of 6 000-frame minibatches)'."""
    passes = f"{budget.epochs} pass{'es' * (budget.epochs != 1)}"
    return (
        f"{count(budget.frames)} frames and {'~' * approx}{count(budget.gradient_steps)} gradient steps "
        f"({passes} of {count(budget.minibatch)}-frame minibatches)"
    )
