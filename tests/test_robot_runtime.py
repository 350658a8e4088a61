"""``hetmarl robot``, ``sim-plant`` and ``deploy-local``: an exported team as separate processes over zenoh.

Everything here is real: tiny trained runs and their ONNX exports, zenoh sessions in peer mode on
the loopback, one OS process per robot and one for the plant, VMAS stepping the world. The
in-process reference is the same ONNX files run by ``deploy.runtime.team_step`` on the plant's
``SimWorld``: the separate processes must match it to the last bit; it matches the PyTorch policy
to 1e-5 (as ``tests/test_export.py`` checks for the files themselves).
"""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import torch

from conftest import exported_runs
from hetmarl.cli import main
from hetmarl.deploy import load_export, load_robot, team_step, wire
from hetmarl.deploy.local import free_port
from hetmarl.deploy.plant import PlantSettings, run_plant
from hetmarl.deploy.ros2 import ATTACHMENT, GID_SIZE, TWIST, TwistPublisher, typestore
from hetmarl.deploy.transport import Endpoints, open_transport
from hetmarl.deploy.world import SimWorld, world_config
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import load_run, policy_for

CASES = {
    # hetgppo: per-robot parameters, give_way's position copy and u_range 0.5; gppo: 3 robots with
    # a communication range that some pairs are within and some not
    "hetgppo": ("give_way", "hetgppo", []),
    "gppo": ("navigation", "gppo", ["env.kwargs.n_agents=3", "env.comm_range=1.0"]),
}
STEPS = 100
ROBOT = [sys.executable, "-m", "hetmarl.deploy.robot_process"]


@pytest.fixture(scope="module")
def teams(tmp_path_factory):
    """Each case's tiny run (one training iteration) and its export, built when first asked for."""
    return exported_runs(tmp_path_factory, CASES)


def read_log(path):
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert "plant" in lines[0] and "summary" in lines[-1]
    return lines[0]["plant"], lines[1:-1], lines[-1]["summary"]


def replay(run, export, head):
    """The in-process team on the plant's world: (observation, lost, actions) per tick."""
    cfg, _ = world_config(str(run))
    world = SimWorld(cfg, head["seed"], head["delay"], head["vel_noise"], head["obs_noise"], head["drop"])
    manifest, robots = load_export(export)
    for _ in range(head["steps"]):
        obs, dropped = world.observation(), world.draw_lost()
        actions = team_step(robots, obs, manifest, dropped)
        yield obs, dropped, actions
        world.apply(actions)


def as_f32(values):
    return np.array(values, dtype=np.float32)


def lockstep_team(run, export, log, n, **conditions):
    """The plant in this process (it has torch loaded already, which saves seconds of start-up) and
    one process per robot, lock-step: every tick waits for every robot."""
    port, team = free_port(), f"exact-{os.getpid()}-{time.monotonic_ns()}"
    endpoint = f"tcp/127.0.0.1:{port}"
    argv = [*ROBOT, str(export), "--connect", endpoint, "--team", team, "--deadline", "10"]
    robots = [subprocess.Popen([*argv, "--agent", str(i)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(n)]
    try:
        settings = PlantSettings(str(run), steps=STEPS, lockstep=True, log=log, team=team, progress=False, **conditions)
        settings.endpoints = Endpoints([endpoint], [])
        assert run_plant(settings) == 0
        outputs = [p.communicate(timeout=30) for p in robots]
    finally:
        for p in robots:
            p.kill()
    assert all(p.returncode == 0 for p in robots), outputs
    return outputs


@pytest.mark.parametrize("case", list(CASES))
def test_separate_robot_processes_act_bit_for_bit_as_the_in_process_team(teams, case, tmp_path):
    run, export = teams(case)
    log = tmp_path / "plant.jsonl"
    lockstep_team(run, export, log, 2 if case == "hetgppo" else 3)
    head, ticks, summary = read_log(log)
    assert len(ticks) == STEPS and sum(summary["actions"]) == STEPS * head["n_agents"]
    for record, (obs, _, actions) in zip(ticks, replay(run, export, head), strict=True):
        assert np.array_equal(as_f32(record["obs"]), obs), f"tick {record['tick']}: the worlds diverged"
        for i, action in enumerate(actions):
            assert np.array_equal(as_f32(record["actions"][i]), action), f"tick {record['tick']}, robot {i}"
    # and the ONNX team acts as the trained PyTorch policy does, to float32 rounding
    cfg, state, _ = load_run(run)
    world = SimWorld(cfg, head["seed"])
    model = policy_for(cfg, state, world.env)
    with torch.no_grad():
        trained = (model.executed(model(torch.tensor([t["obs"] for t in ticks]))[0]) * world.env.u_range).numpy()
    for i in range(head["n_agents"]):
        logged = np.stack([as_f32(t["actions"][i]) for t in ticks])
        np.testing.assert_allclose(logged, trained[:, i, : logged.shape[1]], atol=1e-5, rtol=0)
    if case == "gppo":  # the range mattered: robots heard 0, 1 and 2 neighbours at different ticks
        heard = {len(r["neighbours"]) for t in ticks for r in t["robots"]}
        assert len(heard) >= 2, heard


def test_with_20_percent_message_drop_the_team_runs_to_the_end_and_reports_what_it_lost(teams, tmp_path, capsys):
    run, export = teams("gppo")
    log = tmp_path / "plant.jsonl"
    argv = ["deploy-local", str(run), "--export", str(export), "--lockstep", "--drop", "0.2", "--steps", str(STEPS), "--log", str(log)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    head, ticks, summary = read_log(log)
    assert len(ticks) == STEPS and all(a is not None for t in ticks for a in t["actions"])
    dropped = sum(len(x) for t in ticks for x in t["lost"])
    links = STEPS * 3 * 2
    assert summary["dropped"] == dropped and 0.13 < dropped / links < 0.27  # 600 draws of p = 0.2: ±3.5 sd
    assert f"robot-to-robot messages: {dropped} of {links} dropped by --drop 0.2" in out
    manifest, robots = load_export(export)
    changed = 0
    for record, (obs, lost, actions) in zip(ticks, replay(run, export, head), strict=True):
        assert record["lost"] == lost
        for i, r in enumerate(record["robots"]):
            assert r["dropped"] == lost[i] and not set(r["neighbours"]) & set(lost[i])  # a dropped message is out of range
            assert np.array_equal(as_f32(record["actions"][i]), actions[i]), f"tick {record['tick']}, robot {i}"
        unharmed = team_step(robots, obs, manifest)
        changed += any(not np.array_equal(a, b) for a, b in zip(actions, unharmed))
    assert changed, "no drop ever changed an action: this test could not tell drops from no drops"


@pytest.fixture(scope="module")
def killed(teams, tmp_path_factory):
    """A real-time run of three robots, robot 1 killed (SIGKILL) at tick 20; robot 0 also sends Twists."""
    run, export = teams("gppo")
    root = tmp_path_factory.mktemp("killed")
    log, port, team = root / "plant.jsonl", free_port(), f"kill-{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{port}"
    plant = subprocess.Popen(
        [sys.executable, "-m", "hetmarl", "sim-plant", str(run), "--steps", "60", "--listen", endpoint, "--team", team, "--log", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    twists, robots = [], []
    try:
        with open_transport(Endpoints(["tcp/127.0.0.1:0"], [endpoint])) as listener:  # a ROS 2 robot's stand-in
            key = TwistPublisher(listener, "/robot0/cmd_vel").key  # only for its key; it never publishes
            listener.subscribe(key, lambda _k, payload: twists.append(payload))
            for i in range(3):
                extra = ["--cmd-vel", "/robot0/cmd_vel"] if i == 0 else []
                argv = [*ROBOT, str(export), "--agent", str(i), "--connect", endpoint, "--team", team, *extra]
                robots.append(subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
            wait_until(lambda: log.exists() and len(log.read_text().splitlines()) > 20, seconds=50)
            robots[1].kill()
            killed_at = len(log.read_text().splitlines()) - 1  # ticks logged by then
            outputs = [p.communicate(timeout=50) for p in (plant, *robots)]
            time.sleep(0.2)  # the zero Twist robot 0 sends at its exit
    finally:
        for p in (plant, *robots):  # a failure above leaves no process behind
            if p.poll() is None:
                p.kill()
                p.wait()
    head, ticks, summary = read_log(log)
    return {"ticks": ticks, "summary": summary, "killed_at": killed_at, "procs": [plant, *robots], "outputs": outputs, "twists": twists}


def test_killing_one_robot_leaves_the_others_running_with_it_out_of_range(killed):
    plant, r0, r1, r2 = killed["procs"]
    assert plant.returncode == 0 and r0.returncode == 0 and r2.returncode == 0, killed["outputs"]
    assert r1.returncode == -signal.SIGKILL
    ticks = killed["ticks"]
    assert len(ticks) == 60 and killed["killed_at"] >= 15
    after = [t for t in ticks if t["tick"] > killed["killed_at"] + 5]  # robot 1's token has gone by then
    assert all(t["actions"][1] is None for t in after)
    for i in (0, 2):
        answered = [t["robots"][i] for t in after if t["robots"][i] is not None]
        assert len(answered) >= 0.9 * len(after)  # real time on a shared machine: an odd tick may be late
        assert all(1 in r["missing"] and 1 not in r["neighbours"] for r in answered)
        # a dead neighbour does not hold the tick up: no waiting for it until the deadline (25 ms)
        assert np.median([r["wait_us"] for r in answered]) < 12_500
        assert "the plant ended the run" in killed["outputs"][1 + i][0]


def test_a_robot_publishes_each_action_as_a_ros2_twist_and_a_zero_one_at_exit(killed):
    store = typestore()
    got = [(np.float32(m.linear.x), np.float32(m.linear.y)) for m in (store.deserialize_cdr(p, TWIST) for p in killed["twists"])]
    actions = {t["tick"]: (np.float32(t["actions"][0][0]), np.float32(t["actions"][0][1])) for t in killed["ticks"] if t["actions"][0]}
    # the listener joins by gossip a moment after robot 0 starts publishing: it may miss the first ticks
    first = next(t for t, a in sorted(actions.items()) if a in got)
    assert first < 30 and all(a in got for t, a in actions.items() if t >= first)
    assert got[-1] == (0.0, 0.0) and any(g != (0.0, 0.0) for g in got)


def test_a_twist_has_rmw_zenohs_key_payload_and_attachment():
    received = []
    with open_transport(Endpoints(["tcp/127.0.0.1:0"], [])) as transport:
        publisher = TwistPublisher(transport, "/robot1/cmd_vel", domain=3)
        # the key rmw_zenoh subscribes to; the hash is the one ``ros2 topic info`` reports for Twist
        assert publisher.key == (
            "3/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
        )
        # a plain zenoh subscriber, as rmw_zenoh's is, to see the attachment too
        subscriber = transport.session.declare_subscriber(publisher.key, lambda s: received.append(s))
        before = time.time_ns()
        publisher.publish(np.array([0.25, -0.5], np.float32))
        wait_until(lambda: received)
        publisher.close()
        wait_until(lambda: len(received) == 2)
        subscriber.undeclare()
    first, last = (s.payload.to_bytes() for s in received)
    assert first[:4] == b"\x00\x01\x00\x00"  # CDR, little-endian encapsulation
    message = typestore().deserialize_cdr(first, TWIST)
    assert (message.linear.x, message.linear.y, message.linear.z, message.angular.z) == (0.25, -0.5, 0.0, 0.0)
    stop = typestore().deserialize_cdr(last, TWIST)
    assert (stop.linear.x, stop.linear.y) == (0.0, 0.0)
    attachments = [s.attachment.to_bytes() for s in received]
    assert all(len(a) == ATTACHMENT.size + GID_SIZE for a in attachments)
    (seq1, stamp, size), (seq2, _, _) = (ATTACHMENT.unpack(a[: ATTACHMENT.size]) for a in attachments)
    assert (seq1, seq2, size) == (1, 2, GID_SIZE) and before <= stamp <= time.time_ns()
    assert attachments[0][ATTACHMENT.size :] == attachments[1][ATTACHMENT.size :]  # one publisher, one GID


def wait_until(done, seconds=5.0):
    end = time.monotonic() + seconds
    while not done() and time.monotonic() < end:
        time.sleep(0.01)
    assert done()


def test_ctrl_c_stops_the_plant_and_robots_cleanly(teams):
    run, export = teams("hetgppo")
    argv = [sys.executable, "-m", "hetmarl", "deploy-local", str(run), "--export", str(export), "--steps", "100000"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []

    def read():
        for line in proc.stdout:
            lines.append(line)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        wait_until(lambda: any("tick    20" in line for line in lines), seconds=60)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 130
    finally:
        if proc.poll() is None:  # it did not stop: stop it (it forwards to its children), then kill it
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
    reader.join(5)
    out, err = "".join(lines), proc.stderr.read()
    assert "Traceback" not in err and "Traceback" not in out, err
    assert "plant exited with 130, robot 0 exited with 130, robot 1 exited with 130" in out
    assert out.count("(stopped by signal)") == 2 and "stopped before the end" in out
    for pid in map(int, re.findall(r"pid (\d+)", out.splitlines()[0])):
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def one_line_error(capsys, argv, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in words:
        assert word in err[0], err[0]


def test_bad_input_is_one_line(teams, tmp_path, capsys):
    run, export = teams("hetgppo")
    one_line_error(capsys, ["robot", str(export), "--agent", "5"], "--agent 5", "2 robots", "--agent 0 to 1")
    one_line_error(capsys, ["robot", str(tmp_path), "--agent", "0"], "not a hetmarl export")
    one_line_error(capsys, ["robot", str(export), "--agent", "0", "--listen", "nonsense"], "cannot open the zenoh session", "nonsense")
    one_line_error(capsys, ["robot", str(export), "--agent", "0", "--team", "a/b"], "--team 'a/b'")
    one_line_error(capsys, ["robot", str(export), "--agent", "0", "--cmd-vel", "cmd vel"], "--cmd-vel 'cmd vel'")
    one_line_error(capsys, ["sim-plant", "no_such_scenario"], "unknown scenario", "no run directory")
    one_line_error(capsys, ["sim-plant", str(run), "--drop", "1.5"], "--drop 1.5", "[0, 1]")
    one_line_error(capsys, ["sim-plant", str(run), "--rate", "0"], "--rate 0")
    one_line_error(capsys, ["deploy-local", str(run), "--delay", "-1"], "--delay -1")
    one_line_error(capsys, ["deploy-local", str(tmp_path)], "not a run directory")
    assert list(tmp_path.iterdir()) == []


def test_a_robot_runs_from_a_copy_holding_only_the_manifest_and_its_own_files(teams, tmp_path):
    _, export = teams("hetgppo")
    manifest, robots = load_export(export)
    copy = tmp_path / "robot1"
    copy.mkdir()
    for name in ("manifest.json", "agent_1_message.onnx", "agent_1_policy.onnx"):
        shutil.copy(export / name, copy / name)
    _, robot = load_robot(copy, 1)
    obs = np.linspace(-1, 1, manifest["observation"]["obs_dim"], dtype=np.float32)
    message, received = robots[1].message(obs), np.stack([robots[0].message(obs[::-1].copy())])
    assert np.array_equal(robot.act(robot.message(obs), received), robots[1].act(message, received))
    (copy / "agent_1_policy.onnx").write_bytes(b"not onnx")
    with pytest.raises(HetmarlError, match="does not match the sha256"):
        load_robot(copy, 1)
    with pytest.raises(HetmarlError, match="cannot read"):
        load_robot(copy, 0)


def test_a_payload_that_is_not_ours_is_refused():
    obs = wire.Observation(7, 1, np.arange(3, dtype=np.float32), [0, 2])
    payload = wire.encode_obs(obs)
    back = wire.decode_obs(payload)
    assert (back.tick, back.robot, back.lost) == (7, 1, [0, 2]) and np.array_equal(back.obs, obs.obs)
    for bad, words in (
        (b"XX" + payload[2:], "not a hetmarl payload"),
        (payload[:2] + b"\x09" + payload[3:], "version 9"),
        (payload[:-1], "truncated"),
        (payload + b"\x00", "unexpected bytes"),
        (wire.encode_msg(wire.Message(7, 1, obs.obs)), "kind 2"),
    ):
        with pytest.raises(wire.WireError, match=words):
            wire.decode_obs(bad)
