"""A run under hostile traffic and faults: real router, world and host processes.

A foreign zenoh session on the run's router reads the run's ticks (they are not secret) and
answers them with well-formed but unsealed acts (commands, done, events), stop controls and
stop ticks, and replays genuine ticks; none of it moves a robot, ends or stops the run or
writes an event, and every attempt is counted in summary.json. A host paused for less than
the lease is late, not lost; one paused longer is lost and, resumed, exits saying so; a killed
world still gets a summary.json naming the cause.
"""
import json
import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from deploy.supervisor import run
from runtime.platform import auth, wire
from world.inprocess import run_inprocess

from integration_helpers import PROBE, cmdline, probe_config, processes_mentioning, wait_for

pytestmark = pytest.mark.integration


def _events(out) -> list[dict]:
    return [json.loads(line) for line in open(out / "events.jsonl")]


def test_foreign_session_cannot_move_end_stop_or_write(tmp_path):
    from runtime.platform.transport import Transport, free_port

    cfg = {**probe_config(n=3, max_time=3.0), "run": "rhostile", "finish_roles": ["worker"]}
    # a loaded machine must not make a host miss a deadline (a zero command, another
    # trajectory): this test is about who may command the run, not about deadlines
    cfg["world"] = {**cfg["world"], "deadline": 30.0, "lease": 60.0}
    clean = run_inprocess(cfg, str(tmp_path / "clean"))
    assert clean["reason"] == "timeout" and clean["steps"] == 30
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    sent = {"act": 0, "control": 0, "tick": 0, "replay": 0}
    wrong_key = auth.Sealer(b"\x00" * 32)
    with Transport.router(endpoint) as router, Transport.client(endpoint) as foreign:
        ticks = foreign.subscribe("smartswarm/rhostile/tick")

        def attack() -> None:
            while not stop.is_set():
                got = ticks.recv(timeout=0.05)
                if got is None:
                    continue
                data = got[1]
                try:
                    state = wire.decode_state(data[:-auth.TAG])  # the tick is readable
                except wire.WireError:
                    continue
                for h, rid in (("h0", 0), ("h1", 1), ("h2", 2)):
                    act = wire.ActBatch(state.t, h, np.array([rid], np.int32),
                                        np.full((1, 2), 0.1, np.float32), [b"x"], [{"state": "x"}],
                                        events=[[rid, "forged_event", {"by": "foreign"}]],
                                        done=[[rid, "forged done"]])
                    body = wire.encode_act(act)
                    for payload in (body, wrong_key.seal("act", body)):
                        foreign.put(f"smartswarm/rhostile/act/{h}", payload)
                        sent["act"] += 1
                ctl = wire.pack({"cmd": "stop", "reason": "forged stop"})
                foreign.put("smartswarm/rhostile/control", ctl)
                foreign.put("smartswarm/rhostile/control", wrong_key.seal("control", ctl))
                sent["control"] += 2
                end = wire.StateBatch(state.t, state.time, state.ids, state.xy, state.theta,
                                      state.send, state.packets, [], stop=True)
                foreign.put("smartswarm/rhostile/tick", wire.encode_state(end))
                sent["tick"] += 1
                if state.t > 3:
                    foreign.put("smartswarm/rhostile/tick", data)  # a genuine tick, again
                    sent["replay"] += 1

        attacker = threading.Thread(target=attack, daemon=True)
        attacker.start()
        try:
            summary = run(cfg, str(tmp_path / "run"), router=endpoint)
        finally:
            stop.set()
            attacker.join(timeout=5)
    assert min(sent.values()) > 0, sent
    # Not moved, not ended, not stopped: the same run as without the attacker.
    assert summary["deadline_misses"] == 0, summary
    assert summary["trajectory_sha256"] == clean["trajectory_sha256"]
    assert summary["reason"] == "timeout" and summary["steps"] == 30 and summary["lost"] == [], summary
    assert summary["done"] == {}
    kinds = {e["kind"] for e in _events(tmp_path / "run")}
    assert "forged_event" not in kinds and "done" not in kinds
    rej = summary["rejected"]
    assert rej["act"]["unauthenticated"] > 0 and rej["control"]["unauthenticated"] > 0
    assert rej["tick"]["unauthenticated"] > 0 and rej["tick"]["replayed"] > 0, rej
    assert "malformed" not in rej.get("act", {}), rej
    logs = (tmp_path / "run" / "logs" / "world.log").read_text()
    # Logged at most once per kind per second: far fewer lines than acts dropped.
    lines = logs.count("dropped unauthenticated act")
    assert 0 < lines < rej["act"]["unauthenticated"], (lines, rej)
    assert processes_mentioning(str(tmp_path)) == []


def _host_pids(out, host: str) -> list[int]:
    def after(args, flag):
        return args[args.index(flag) + 1] if flag in args[:-1] else None

    return [p for p in processes_mentioning(str(out)) if after(cmdline(p), "--host") == host]


RUN = "import json, sys; from deploy.supervisor import run; run(json.load(open(sys.argv[1])), sys.argv[2])"


def _paused_run(tmp_path, name: str, pause_until, world: dict, until=None):
    """A 3-robot probe run (``world`` fields set) in a child process; host h1 paused by SIGSTOP
    until ``pause_until(out)`` holds, then resumed; the run then goes to its end, or, given
    ``until``, is interrupted once ``until(out)`` holds. Returns (summary, out dir)."""
    out = tmp_path / name
    cfg = probe_config(n=3, max_time=6.0 if until is None else 100000.0)
    cfg["world"].update(world)
    (tmp_path / f"{name}.json").write_text(json.dumps(cfg))
    sup = subprocess.Popen([sys.executable, "-c", RUN, str(tmp_path / f"{name}.json"), str(out)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        traj = out / "trajectory.csv"
        wait_for(lambda: traj.exists() and traj.stat().st_size > 2_000, 90, "the run to step")
        pid = wait_for(lambda: _host_pids(out, "h1"), 30, "host h1")[0]
        os.kill(pid, signal.SIGSTOP)
        try:
            wait_for(lambda: pause_until(out), 90, "the world to notice the paused host")
        finally:
            os.kill(pid, signal.SIGCONT)
        if until is not None:
            wait_for(lambda: until(out), 60, "the resumed host")
            sup.send_signal(signal.SIGINT)
        _, err = sup.communicate(timeout=120)
    finally:
        if sup.poll() is None:
            sup.kill()
            sup.communicate()
    assert sup.returncode == 0, err
    wait_for(lambda: processes_mentioning(str(out)) == [], 30, "every child to exit")
    return json.loads((out / "summary.json").read_text()), out


def test_a_pause_shorter_than_the_lease_is_late_not_lost(tmp_path):
    def missed_twice(out):
        return sum(e["kind"] == "deadline_missed" for e in _events(out)) >= 2

    def answering_again(out):
        ev = _events(out)
        last_miss = max(e["step"] for e in ev if e["kind"] == "deadline_missed")
        return any(e["kind"] == "nbr" and e["robot"] == 1 and e["step"] > last_miss + 10
                   for e in ev)

    summary, out = _paused_run(tmp_path, "short", missed_twice,
                               {"deadline": 0.5, "misses_lost": 40, "lease": 30.0},
                               until=answering_again)
    assert summary["reason"] == "interrupted"
    assert summary["lost"] == [] and not summary["degraded"]
    assert summary["deadline_misses"] >= 2
    log = (out / "logs" / "h1.log").read_text()
    assert "lost" not in log and "Traceback" not in log


def test_a_pause_longer_than_the_lease_is_lost_and_the_host_exits(tmp_path):
    def lost(out):
        return any(e["kind"] == "lost" for e in _events(out))

    def said(out):
        log = (out / "logs" / "h1.log").read_text()
        return "declared its robots [1] lost" in log or "paused past the 2.0 s lease" in log

    summary, out = _paused_run(tmp_path, "long", lost,
                               {"deadline": 0.5, "misses_lost": 1000, "lease": 2.0}, until=said)
    ev = _events(out)
    first_lost = min(e["step"] for e in ev if e["kind"] == "lost")
    assert any(e["kind"] == "deadline_missed" and e["step"] < first_lost for e in ev)
    assert [e["why"] for e in ev if e["kind"] == "lost"] == ["liveliness token lost"]
    assert summary["reason"] == "interrupted"
    assert summary["lost"] == [1] and summary["degraded"] is True


def test_a_killed_world_still_leaves_a_summary_naming_it(tmp_path):
    out = tmp_path / "run"
    sup = subprocess.Popen(
        [sys.executable, "-m", "deploy", "run", "--script", PROBE, "--workers", "3",
         "--max-time", "100000", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        traj = out / "trajectory.csv"
        wait_for(lambda: traj.exists() and traj.stat().st_size > 2_000, 90, "the run to step")
        world = [p for p in processes_mentioning(str(out)) if "world" in cmdline(p)]
        os.kill(world[0], signal.SIGKILL)
        _, err = sup.communicate(timeout=60)
    finally:
        if sup.poll() is None:
            sup.kill()
            sup.communicate()
    assert sup.returncode == 4, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reason"] == "world killed (signal 9)" and not summary["completed"]
    assert len(summary["trajectory_sha256"]) == 64  # the recording so far, digested
    wait_for(lambda: processes_mentioning(str(out)) == [], 30, "every child to exit")


def test_a_lost_member_is_forgotten_and_the_survivors_complete_degraded(tmp_path):
    """Liveliness -> the world's ``lost`` -> every tick's dead list -> ``robot.lost`` and
    barriers that forget the dead -> completed by the survivors, degraded, exit 3."""
    waiter = os.path.join(os.path.dirname(PROBE), "barrier_waiter.py")
    out = tmp_path / "run"
    sup = subprocess.Popen(
        [sys.executable, "-m", "deploy", "run", "--script", waiter, "--workers", "4",
         "--max-time", "100000", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        traj = out / "trajectory.csv"
        wait_for(lambda: traj.exists() and traj.stat().st_size > 1_000, 90, "the run to step")
        assert not any(e["kind"] == "passed" for e in _events(out))  # waiting for robot 3
        os.kill(_host_pids(out, "h3")[0], signal.SIGKILL)
        _, err = sup.communicate(timeout=120)
    finally:
        if sup.poll() is None:
            sup.kill()
            sup.communicate()
    assert sup.returncode == 3, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["degraded"] and summary["lost"] == [3]
    passed = {e["robot"]: e["lost"] for e in _events(out) if e["kind"] == "passed"}
    assert passed == {0: [3], 1: [3], 2: [3]}
    wait_for(lambda: processes_mentioning(str(out)) == [], 30, "every child to exit")
