"""Every command fed every kind of damaged file: one line naming the file, exit 2, nothing written.

One tiny give_way run (2 agents, a success metric) is trained per module; each case damages a
fresh copy of it, or a fresh input file, so no case can see another's damage.
"""

import io
import random
import shutil

import pytest
import torch
import yaml

from hetmarl.cli import main
from hetmarl.paper.scales import SCALE_DIR
from hetmarl.presets import resolve_config
from hetmarl.train import train

TINY = ["env.max_steps=50", "ppo.batch_size=100", "ppo.minibatch_size=50", "ppo.epochs=1", "train.iterations=1", "train.update_threads=1"]
# Should a damaged --config go unnoticed, the training it starts is seconds, not minutes.
TINY_FLAGS = [a for kv in TINY for a in ("--set", kv)]

# Valid input files. Their first halves are not valid files themselves: a cut that happens to
# land between two complete optional keys leaves a valid file that no reader could tell apart.
CONFIG_FILE = "ppo:\n  batch_size: 100\n  minibatch_size: 50\n  epochs: 1\ntrain:\n  iterations: 1\n"
SWEEP_FILE = (
    "scenario: give_way\npreset: fast\n"
    "set: {env.max_steps: 50, ppo.batch_size: 100, ppo.minibatch_size: 50, ppo.epochs: 1, train.iterations: 1}\n"
    "grid:\n  model.name: [gppo]\nseeds: [0]\nname: tiny\n"
)


# --------------------------------------------------------------------------- damage
def _torch_bytes(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _csv_with_text_cell(text: str) -> str:
    lines = text.splitlines()
    cells = lines[1].split(",")
    cells[1] = "oops"
    return "\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n"


def _csv_without_iteration(text: str) -> str:
    lines = text.splitlines()
    header = lines[0].split(",")
    header[header.index("iteration")] = "step"
    return "\n".join([",".join(header), *lines[1:]]) + "\n"


def _first_half_of_lines(data: bytes) -> bytes:
    lines = data.splitlines(keepends=True)
    return b"".join(lines[: len(lines) // 2])


YAML_DAMAGE = {
    "list": lambda data: b"- env\n- model\n",
    "scalar": lambda data: b"just some words\n",
}
# A run's config.yaml cut between two lines is valid YAML: only a check for its sections sees it.
RUN_CONFIG_DAMAGE = {**YAML_DAMAGE, "truncated-at-line": lambda data: _first_half_of_lines(data)}
CSV_DAMAGE = {
    "text-cell": lambda data: _csv_with_text_cell(data.decode()).encode(),
    "no-iteration": lambda data: _csv_without_iteration(data.decode()).encode(),
}
CHECKPOINT_DAMAGE = {
    "tensor": lambda data: _torch_bytes(torch.zeros(3)),
    "missing-keys": lambda data: _torch_bytes({"iteration": 1, "model": {}}),
}
COMMON_DAMAGE = {
    "empty": lambda data: b"",
    "truncated": lambda data: data[: len(data) // 2],
    "random": lambda data: random.Random(0).randbytes(512),
}


def damages(kinds: dict) -> dict:
    return {**COMMON_DAMAGE, **kinds}


def damage(path, how) -> None:
    path.write_bytes(how(path.read_bytes()))


# --------------------------------------------------------------------------- commands
SWEEP_FLAGS = ["--levels", "0:1:2", "--episodes", "2", "--no-progress"]


def run_commands(best: bool = False) -> dict:
    """Commands on a run directory; ``best``: the ones that read a checkpoint, told to read best.pt."""
    which = ["--checkpoint", "best"] if best else []
    return {
        "eval": lambda run, out: ["eval", run, "--episodes", "2", *which],
        "render": lambda run, out: ["render", run, "--out", out / "x.gif", "--steps", "2", *which],
        "vector-field": lambda run, out: ["vector-field", run, "--out", out / "f.png", "--grid", "3"],
        "noise-sweep": lambda run, out: ["noise-sweep", run, *SWEEP_FLAGS, "--out", out / "f.png"],
        "plot-training": lambda run, out: ["plot-training", run, "--out", out / "f.png"],
        "plot-training-noise": lambda run, out: ["plot-training-noise", run, "--out", out / "f.png"],
        "resume": lambda run, out: ["train", "--resume", run, "--no-progress"],
    }


FILE_COMMANDS = {
    "config": lambda file, out: ["train", "give_way", "--config", file, "--out", out / "run", "--no-progress", *TINY_FLAGS],
    "sweep": lambda file, out: ["sweep", file, "--out", out / "sweep", "--workers", "1"],
    "scale": lambda file, out: ["reproduce", "fig3-vector-field", "--scale", file, "--out", out / "repro", "--workers", "1"],
}

# (file under the run, its damage kinds, the commands that read it, the name the error must give)
RUN_FILES = [
    ("config.yaml", damages(RUN_CONFIG_DAMAGE), run_commands(), "config.yaml"),
    ("metrics.csv", damages(CSV_DAMAGE), {k: run_commands()[k] for k in ("plot-training", "plot-training-noise")}, "metrics.csv"),
    ("checkpoints/iter_000001.pt", damages(CHECKPOINT_DAMAGE), {k: run_commands()[k] for k in ("eval", "render")}, "iter_000001.pt"),
    ("checkpoints/best.pt", damages(CHECKPOINT_DAMAGE), {k: run_commands(best=True)[k] for k in ("eval", "render")}, "best.pt"),
]
INPUT_FILES = [
    ("config", "tiny_config.yaml", lambda: CONFIG_FILE.encode()),
    ("sweep", "tiny_sweep.yaml", lambda: SWEEP_FILE.encode()),
    ("scale", "tiny_scale.yaml", lambda: (SCALE_DIR / "smoke.yaml").read_bytes()),
]


def run_file_cases():
    for rel, kinds, commands, name in RUN_FILES:
        for kind, how in kinds.items():
            for command, argv in commands.items():
                yield pytest.param(rel, how, argv, name, id=f"{rel.rsplit('/', 1)[-1]}-{kind}-{command}")


def input_file_cases():
    for command, name, valid in INPUT_FILES:
        for kind, how in damages(YAML_DAMAGE).items():
            yield pytest.param(name, valid, how, FILE_COMMANDS[command], id=f"{command}-{kind}")


# --------------------------------------------------------------------------- checks
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    cfg = resolve_config("give_way", "fast", overrides=["model.name=hetgppo", *TINY])
    return train(cfg, out=tmp_path_factory.mktemp("damaged") / "run", tensorboard=False).run_dir


def snapshot(root) -> dict:
    """Every path under root with its size and mtime: any write, even an empty directory, shows."""
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


def assert_refused(capsys, argv, root, name) -> None:
    before = snapshot(root)
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("hetmarl: error: ") and lines[0].strip() != "hetmarl: error:", err
    assert "Traceback" not in err and name in lines[0], err
    assert snapshot(root) == before


@pytest.mark.parametrize("rel, how, argv, name", list(run_file_cases()))
def test_damaged_run_file_is_one_line_and_writes_nothing(trained, tmp_path, capsys, rel, how, argv, name):
    run, out = tmp_path / "run", tmp_path / "out"
    shutil.copytree(trained, run)
    out.mkdir()
    damage(run / rel, how)
    assert_refused(capsys, argv(run, out), tmp_path, name)
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("name, valid, how, argv", list(input_file_cases()))
def test_damaged_input_file_is_one_line_and_writes_nothing(tmp_path, capsys, name, valid, how, argv):
    file, out = tmp_path / name, tmp_path / "out"
    file.write_bytes(valid())
    out.mkdir()
    damage(file, how)
    assert_refused(capsys, argv(file, out), tmp_path, name)
    assert list(out.iterdir()) == []


def test_valid_input_files_are_valid():
    """The damaged files start from files the readers accept (else a case proves nothing)."""
    assert yaml.safe_load(CONFIG_FILE)["train"] == {"iterations": 1}
    from hetmarl.paper.scales import load_scale
    from hetmarl.sweeps import load_sweep

    assert load_sweep(yaml.safe_load(SWEEP_FILE)).name == "tiny"
    assert load_scale(SCALE_DIR / "smoke.yaml").name == "smoke"
