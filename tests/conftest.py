import pytest
import torch

from hetmarl.presets import resolve_config

torch.set_num_threads(1)

TINY = [
    "ppo.batch_size=800",
    "ppo.minibatch_size=400",
    "ppo.epochs=2",
    "train.iterations=3",
    "train.checkpoint_every=1",
    # One thread: tests may share the machine, and two threads on a busy 2-core machine crawl.
    "train.update_threads=1",
    # A narrow model keeps each test's training short; tests/data/same_numbers.json holds this width.
    "model.hidden=48",
    "model.activation=tanh",
    # float32 on every machine (the default, auto, is bf16 where the hardware has it), so that a
    # test's numbers do not depend on the CPU it runs on.
    "train.precision=fp32",
]


def tiny_config(scenario="het_mass", model="hetgppo", extra=()):
    """A real but very small training config (4 envs x 200 steps on het_mass)."""
    return resolve_config(scenario, "fast", overrides=[f"model.name={model}", *TINY, *extra])


@pytest.fixture
def tiny():
    return tiny_config


ONE_ITERATION = ["train.iterations=1", "ppo.epochs=1", "ppo.batch_size=400", "ppo.minibatch_size=400", "env.max_steps=50"]
"""A run of one tiny training iteration: enough to export and deploy, in a second or two."""


def exported_runs(tmp_path_factory, cases: dict):
    """``get(case) -> (run dir, export dir)`` for ``cases[case] = (scenario, family, overrides)``:
    a one-iteration run and its ``hetmarl export``, each built when first asked for."""
    from hetmarl.cli import main
    from hetmarl.training import train

    built = {}

    def get(case):
        if case not in built:
            scenario, family, extra = cases[case]
            root = tmp_path_factory.mktemp(case)
            train(tiny_config(scenario, family, [*ONE_ITERATION, *extra]), out=root / "run", tensorboard=False)
            assert main(["export", str(root / "run"), "--out", str(root / "export")]) == 0
            built[case] = (root / "run", root / "export")
        return built[case]

    return get
