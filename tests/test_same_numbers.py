"""Short runs give, bit for bit, the metrics and final weights recorded in tests/data/same_numbers.json
before the training core was restructured (commit a0844a5), and a committed run resumed from its
format-1 checkpoint trains the iteration it trained then. The records predate the keys of
``rundir.ADDED_LATER``, so the short runs train with the values those keys list, as every run
whose config.yaml lacks them reads."""

import hashlib
import json
import math
import shutil
from pathlib import Path

import pytest

from conftest import tiny_config
from hetmarl.checkpoint import CheckpointDir, load_checkpoint
from hetmarl.logger import read_metrics
from hetmarl.rundir import ADDED_LATER
from hetmarl.training import train

ROOT = Path(__file__).resolve().parents[1]
RECORDED = json.loads((ROOT / "tests" / "data" / "same_numbers.json").read_text())
SHORT_RUNS = sorted(k for k in RECORDED if "overrides" in RECORDED[k])


def weights_sha256(state: dict) -> str:
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def recorded_form(rows: list[dict]) -> list[dict]:
    """Rows as the record keeps them: no wall-clock columns but frames, NaN as "nan"."""
    keep = lambda k: not k.startswith("time/") or k == "time/frames"  # noqa: E731
    return [{k: "nan" if isinstance(v, float) and math.isnan(v) else v for k, v in row.items() if keep(k)} for row in rows]


@pytest.mark.parametrize("case", SHORT_RUNS)
def test_a_short_run_gives_the_recorded_metrics_and_weights(tmp_path, case):
    want = RECORDED[case]
    overrides = [*want["overrides"], *(f"{section}.{key}={value}" for (section, key), value in ADDED_LATER.items())]
    result = train(tiny_config(want["scenario"], want["model"], overrides), out=tmp_path / "run", tensorboard=False)
    assert recorded_form(read_metrics(result.run_dir / "metrics.csv")) == want["metrics"]
    state = load_checkpoint(CheckpointDir(result.run_dir, 3).latest())
    assert weights_sha256(state["model"]) == want["weights_sha256"]


def test_a_committed_run_resumes_from_its_format_1_checkpoint_with_the_recorded_numbers(tmp_path):
    want = RECORDED["resume-committed-run"]
    run = tmp_path / "run"
    shutil.copytree(ROOT / want["run"], run)
    assert load_checkpoint(CheckpointDir(ROOT / want["run"], 1).latest()) is not None
    train(resume=run, iterations=want["iterations"], tensorboard=False)
    assert recorded_form(read_metrics(run / "metrics.csv"))[-1:] == want["metrics"]
