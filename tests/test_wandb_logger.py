"""The optional Weights & Biases sink of MetricsLogger: offline runs in the run directory, and clear errors."""

import json
import struct
import sys
import time

import pytest

from hetmarl.config import Config
from hetmarl.errors import HetmarlError
from hetmarl.logger import MetricsLogger, _wandb_mode, _wandb_run_id

RECORD_BLOCK = 32768  # the .wandb file is a LevelDB-style log: 32 KiB blocks of chunks


@pytest.fixture
def offline_wandb(tmp_path, monkeypatch):
    """Offline, quiet, no console capture or system stats, and nothing written outside tmp_path."""
    pytest.importorskip("wandb")
    env = {"WANDB_MODE": "offline", "WANDB_SILENT": "true", "WANDB_CONSOLE": "off", "WANDB__DISABLE_STATS": "true"}
    env |= {"WANDB__DISABLE_META": "true", "WANDB_DIR": str(tmp_path / "run" / "wandb")}
    env |= {f"WANDB_{d}_DIR": str(tmp_path / d.lower()) for d in ("CONFIG", "CACHE", "DATA")}
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    run = tmp_path / "run"
    run.mkdir()
    return run


def records(path) -> list:
    """Every record of an offline run's .wandb file, decoded with wandb's own protobufs."""
    from wandb.proto import wandb_internal_pb2 as pb

    data, pos, parts, out = path.read_bytes(), 7, b"", []
    assert data[:4] == b":W&B"
    while pos + 7 <= len(data):
        if RECORD_BLOCK - pos % RECORD_BLOCK < 7:  # a block's tail too short for a chunk header is padding
            pos += RECORD_BLOCK - pos % RECORD_BLOCK
            continue
        length, kind = struct.unpack_from("<HB", data, pos + 4)
        if pos + 7 + length > len(data):  # a chunk still being written
            break
        parts, pos = parts + data[pos + 7 : pos + 7 + length], pos + 7 + length
        if kind in (1, 4):  # a FULL record, or the LAST chunk of one
            out.append(pb.Record.FromString(parts))
            parts = b""
    return out


def finished_history(path, timeout: float = 60.0) -> dict[int, dict]:
    """step -> logged values, once the file holds the run's exit record. wandb's service process
    writes the file and may still be flushing it when ``finish()`` returns on a busy machine."""
    deadline = time.monotonic() + timeout
    found = records(path)
    while not any(r.HasField("exit") for r in found) and time.monotonic() < deadline:
        time.sleep(0.2)
        found = records(path)
    kinds = [r.WhichOneof("record_type") for r in found]
    assert "exit" in kinds, f"{path.name} has no exit record after {timeout:.0f} s; records: {kinds}"
    rows = {}
    for record in found:
        if record.HasField("history"):
            items = {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in record.history.item}
            rows[items["_step"]] = items
    return rows


def test_offline_run_logs_every_row_in_the_run_directory(offline_wandb):
    logger = MetricsLogger(offline_wandb, tensorboard=False, wandb="hetmarl-test", config={"train": {"seed": 7}})
    for it in (1, 2, 3):
        logger.log(it, {"rollout/reward_mean": 0.5 * it, "rollout/success": float("nan")})
    run_id = (offline_wandb / "wandb" / "run_id").read_text().strip()
    assert logger.wandb.run.id == run_id and logger.wandb.run.name == "run" and logger.wandb.run.config["train"] == {"seed": 7}
    logger.close()
    (run_dir,) = (offline_wandb / "wandb").glob(f"offline-run-*-{run_id}")
    rows = finished_history(run_dir / f"run-{run_id}.wandb")
    assert sorted(rows) == [1, 2, 3]
    assert rows[3]["rollout/reward_mean"] == 1.5 and "rollout/success" not in rows[3]  # NaN placeholders stay out


def test_a_resumed_run_keeps_its_wandb_id(tmp_path):
    path = tmp_path / "run_id"
    first = _wandb_run_id(path, resumed=False)
    assert _wandb_run_id(path, resumed=True) == first
    assert _wandb_run_id(path, resumed=False) != first  # a fresh start (or --overwrite) is a new W&B run


def test_unreachable_wandb_means_offline_without_waiting(monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_BASE_URL", "http://127.0.0.1:9")  # the discard port: refused at once
    assert _wandb_mode() == "offline"
    monkeypatch.setenv("WANDB_MODE", "disabled")
    assert _wandb_mode() is None  # the user's choice, read by wandb itself


def test_missing_wandb_names_the_extra_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)  # makes `import wandb` fail as if not installed
    with pytest.raises(HetmarlError, match=r"pip install 'hetmarl\[wandb\]'") as err:
        MetricsLogger(tmp_path, tensorboard=False, wandb="hetmarl-test")
    assert "\n" not in str(err.value) and not (tmp_path / "metrics.csv").exists()


@pytest.mark.parametrize("name", ["", "team/project", "a:b"])
def test_bad_project_name_is_one_line(name):
    cfg = Config()
    cfg.train.wandb = name
    with pytest.raises(HetmarlError, match="train.wandb"):
        cfg.validate()
