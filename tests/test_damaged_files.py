"""Every command fed every kind of damaged file: one line naming the file, exit 2, nothing written.

One tiny give_way run (2 agents, a success metric) is trained per module, and exported; each case
damages a fresh copy of it, of its export, of a robot's bag or of an input file, so no case can
see another's damage.
"""

import hashlib
import io
import json
import random
import shutil
import sqlite3
import tempfile
from contextlib import closing
from pathlib import Path

import pytest
import torch
import yaml

from hetmarl.calibration.log import MIN_STEPS, read_log
from hetmarl.cli import main
from hetmarl.deploy import load_export
from hetmarl.paper.scales import SCALE_DIR
from hetmarl.presets import resolve_config
from hetmarl.training import train
from test_calibrate import EXAMPLE, MAX_DELAY, TOPICS, write_bag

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


def _edited_json(edit):
    def edited(data: bytes) -> bytes:
        value = json.loads(data)
        edit(value)
        return json.dumps(value).encode()

    return edited


def _set(key, value):
    return lambda manifest: manifest.update({key: value})


# A manifest that is valid JSON but not whole: running the export would reach for what is missing.
MANIFEST_DAMAGE = {
    "format-only": lambda data: b'{"format": "hetmarl-export"}',
    "no-n_agents": _edited_json(lambda m: m.pop("n_agents")),
    "text-n_agents": _edited_json(_set("n_agents", "2")),
    "agent-without-policy-file": _edited_json(lambda m: m["agents"][0].pop("policy_file")),
    "one-agent-short": _edited_json(lambda m: m.update(agents=m["agents"][1:])),
}
# What the line must say besides the file's name: the key that is missing or wrong.
MANIFEST_WORDS = {
    "format-only": ("'n_agents'",),
    "no-n_agents": ("no key 'n_agents' (an integer)",),
    "text-n_agents": ("'n_agents' is the string \"2\"", "an integer"),
    "agent-without-policy-file": ("'agents[0].policy_file'",),
    "one-agent-short": ("n_agents 2 but 1 in agents",),
}
# An ONNX file of the export replaced by the robot's other model: a valid model, but not this one.
OTHER_MODEL = "the-other-model"
# A ROS 2 bag's messages (its SQLite storage's data column) replaced by bytes no decoder reads:
# a CDR header, then a string length of 2**32 - 1 where each message's header.frame_id starts.
UNDECODABLE = b"\x00\x01\x00\x00" + b"\xff" * 60


def _undecodable_messages(data: bytes) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bag.db3"
        path.write_bytes(data)
        with closing(sqlite3.connect(path)) as db, db:
            db.execute("UPDATE messages SET data = ?", (UNDECODABLE,))
        return path.read_bytes()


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


# Robot 0 reads the manifest and its own two files. The endpoint is one zenoh refuses: should a
# damage go unnoticed, the robot stops at opening its session, with a line that names no file,
# instead of waiting for a plant.
ROBOT = lambda export: ["robot", export, "--agent", "0", "--listen", "nonsense"]
# (file under the export, its damage kinds)
EXPORT_FILES = [
    ("manifest.json", damages(MANIFEST_DAMAGE)),
    ("agent_0_message.onnx", damages({OTHER_MODEL: None})),
    ("agent_0_policy.onnx", damages({OTHER_MODEL: None})),
]
# With the bag's topics calibrate reads its messages; without, it lists its topics.
BAG_COMMANDS = {
    "topics": lambda bag: ["calibrate", bag, "--scenario", "give_way", *TOPICS, *MAX_DELAY],
    "no-topics": lambda bag: ["calibrate", bag, "--scenario", "give_way"],
}
# (file of a bag, its damage kinds, the commands): a ROS 1 bag is one file, a ROS 2 bag a
# directory with a metadata.yaml and a storage file; the line names the bag.
BAG_FILES = [
    ("robot1.bag", damages({}), BAG_COMMANDS),
    ("robot1/metadata.yaml", damages({}), BAG_COMMANDS),
    ("robot1/robot1.db3", damages({}), BAG_COMMANDS),
    # Its topics stay readable: only reading the messages finds this damage.
    ("robot1/robot1.db3", {"undecodable-messages": _undecodable_messages}, {"topics": BAG_COMMANDS["topics"]}),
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


def export_file_cases():
    for rel, kinds in EXPORT_FILES:
        for kind, how in kinds.items():
            yield pytest.param(rel, kind, how, id=f"{rel}-{kind}")


def bag_file_cases():
    for rel, kinds, commands in BAG_FILES:
        for kind, how in kinds.items():
            for command, argv in commands.items():
                yield pytest.param(rel, how, argv, id=f"{rel.rsplit('/', 1)[-1]}-{kind}-{command}")


# --------------------------------------------------------------------------- checks
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    cfg = resolve_config("give_way", "fast", overrides=["model.name=hetgppo", *TINY])
    return train(cfg, out=tmp_path_factory.mktemp("damaged") / "run", tensorboard=False).run_dir


@pytest.fixture(scope="module")
def exported(trained, tmp_path_factory):
    out = tmp_path_factory.mktemp("damaged-export") / "export"
    assert main(["export", str(trained), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """The example robot log (on its own step, 0.05 s) as a ROS 1 bag and as a ROS 2 bag."""
    log, root = read_log(EXAMPLE, 0.05), tmp_path_factory.mktemp("damaged-bags")
    return write_bag(log, root / "robot1.bag"), write_bag(log, root / "robot1")


def snapshot(root) -> dict:
    """Every path under root with its size and mtime: any write, even an empty directory, shows."""
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


def assert_refused(capsys, argv, root, name, *words) -> str:
    """The command refuses with one line that names ``name`` and says ``words``; returns the line."""
    before = snapshot(root)
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("hetmarl: error: ") and lines[0].strip() != "hetmarl: error:", err
    assert "Traceback" not in err and name in lines[0], err
    for word in words:
        assert word in lines[0], lines[0]
    assert snapshot(root) == before
    return lines[0]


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


@pytest.mark.parametrize("kind", ["truncated", "random"])
def test_a_corrupt_checkpoints_reason_is_quoted_in_whole_words(trained, tmp_path, capsys, kind):
    """torch's reason runs to hundreds of characters: what the line quotes of it ends at a word."""
    run, out = tmp_path / "run", tmp_path / "out"
    shutil.copytree(trained, run)
    out.mkdir()
    checkpoint = run / "checkpoints" / "iter_000001.pt"
    damage(checkpoint, COMMON_DAMAGE[kind])
    with pytest.raises(Exception) as raised:
        torch.load(checkpoint, weights_only=True)
    words = str(raised.value).split()
    line = assert_refused(capsys, ["snd", run, "--episodes", "2", "--out", out / "snd.png"], tmp_path, "iter_000001.pt")
    quoted = line.split("not a hetmarl checkpoint (", 1)[1].removesuffix(")").removesuffix("...").split()
    assert quoted and quoted == words[: len(quoted)], line
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("rel, kind, how", list(export_file_cases()))
def test_damaged_export_file_is_one_line_naming_it(exported, tmp_path, capsys, rel, kind, how):
    """An ONNX file is damaged with its sha256 in the manifest updated to match, as if exported so."""
    export = tmp_path / "export"
    shutil.copytree(exported, export)
    if kind == OTHER_MODEL:
        other = rel.replace("message", "policy") if "message" in rel else rel.replace("policy", "message")
        shutil.copy(export / other, export / rel)
    else:
        damage(export / rel, how)
    if rel.endswith(".onnx"):
        manifest = json.loads((export / "manifest.json").read_text())
        manifest["sha256"][rel] = hashlib.sha256((export / rel).read_bytes()).hexdigest()
        (export / "manifest.json").write_text(json.dumps(manifest))
    assert_refused(capsys, ROBOT(export), tmp_path, rel, *MANIFEST_WORDS.get(kind, ()))


@pytest.mark.parametrize("rel, how, argv", list(bag_file_cases()))
def test_damaged_bag_is_one_line_naming_it(bags, tmp_path, capsys, rel, how, argv):
    for bag in bags:
        (shutil.copytree if bag.is_dir() else shutil.copy)(bag, tmp_path / bag.name)
    damage(tmp_path / rel, how)
    bag = rel.split("/")[0]
    assert_refused(capsys, argv(tmp_path / bag), tmp_path, repr(str(tmp_path / bag)), "not a readable ROS", "a CSV file")


def test_valid_exports_and_bags_are_valid(exported, bags):
    """The damaged exports and bags start from ones the readers accept (else a case proves nothing)."""
    manifest, robots = load_export(exported)
    assert manifest["n_agents"] == len(robots) == 2
    for bag in bags:
        assert len(read_log(bag, 0.05, "/robot1/cmd_vel", "/robot1/odom").t) > MIN_STEPS


def test_valid_input_files_are_valid():
    """The damaged files start from files the readers accept (else a case proves nothing)."""
    assert yaml.safe_load(CONFIG_FILE)["train"] == {"iterations": 1}
    from hetmarl.paper.scales import load_scale
    from hetmarl.sweeps import load_sweep

    assert load_sweep(yaml.safe_load(SWEEP_FILE)).name == "tiny"
    assert load_scale(SCALE_DIR / "smoke.yaml").name == "smoke"
