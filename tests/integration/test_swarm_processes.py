"""End to end: embedded zenoh router, the world process and 12 robot host processes."""
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from deploy.supervisor import run
from world.inprocess import run_inprocess

from integration_helpers import PROBE, cmdline, probe_config, processes_mentioning, wait_for

pytestmark = pytest.mark.integration


def _after(args: list[str], flag: str) -> str | None:
    return args[args.index(flag) + 1] if flag in args[:-1] else None


def _interrupt(sup: subprocess.Popen) -> None:
    """SIGINT to a `smartswarm run` process: it must exit 130 within a minute (killed if not)."""
    sup.send_signal(signal.SIGINT)
    try:
        _, err = sup.communicate(timeout=60)
    finally:
        if sup.poll() is None:
            sup.kill()
            sup.communicate()
    assert sup.returncode == 130, err


def test_range_determinism_and_packing(tmp_path):
    cfg = probe_config()
    a = run(cfg, str(tmp_path / "a"))
    assert a["completed"] and a["steps"] == 300 and a["lost"] == [] and a["deadline_misses"] == 0
    assert processes_mentioning(str(tmp_path)) == []

    # Range: every neighbour a robot perceived at step t was within range at step t.
    traj = pd.read_csv(tmp_path / "a" / "trajectory.csv").set_index(["step", "id"])
    heard = 0
    for line in open(tmp_path / "a" / "events.jsonl"):
        ev = json.loads(line)
        if ev["kind"] != "nbr":
            continue
        me = traj.loc[(ev["step"], ev["robot"])]
        for j, d in zip(ev["ids"], ev["dist"]):
            other = traj.loc[(ev["step"], j)]
            true = float(np.hypot(me.x - other.x, me.y - other.y))
            assert true <= 1.0 + 1e-5, f"robot {ev['robot']} heard {j} at {true} m"
            assert abs(true - d) < 1e-4  # no range noise: measured = true (float32, 6 decimals)
            heard += 1
    assert heard > 1000  # robots did hear each other

    b = run(cfg, str(tmp_path / "b"), launch="spawn")  # one interpreter per host, no fork
    packed = run(cfg, str(tmp_path / "c"), pack=4)
    local = run_inprocess(cfg, str(tmp_path / "d"))
    assert a["trajectory_sha256"] == b["trajectory_sha256"]
    assert packed["trajectory_sha256"] == a["trajectory_sha256"]
    assert local["trajectory_sha256"] == a["trajectory_sha256"]
    assert processes_mentioning(str(tmp_path)) == []


def test_a_checkpointed_run_over_zenoh_is_the_inprocess_run(tmp_path):
    """world.checkpoint_every: the world process round-trips its physics where the in-process
    run checkpoints it whole; 40 aggregating robots push each other at every checkpoint, so
    without the round trip the trajectories would part. A run of processes stopped past a
    checkpoint (the hosts' shares and the world's core in one file) goes on from it as
    processes, or in this process, to the trajectory of the run straight through."""
    from world import checkpoint

    rng = np.random.default_rng(5)
    robots = [{"id": i, "role": "worker", "script": "agents.examples.aggregate:Aggregate",
               "x": float(x), "y": float(y), "theta": float(rng.uniform(-3, 3))}
              for i, (x, y) in enumerate(rng.uniform(-1.5, 1.5, (40, 2)))]
    cfg = {"seed": 5, "max_time": 30.0, "robots": robots,
           "world": {"record_every": 1, "checkpoint_every": 5.0}}
    zen = run(cfg, str(tmp_path / "zenoh"), pack=10)
    local = run_inprocess(cfg, str(tmp_path / "local"))
    plain = run_inprocess({**cfg, "world": {"record_every": 1}}, str(tmp_path / "plain"))
    assert zen["completed"] and zen["deadline_misses"] == 0
    assert zen["trajectory_sha256"] == local["trajectory_sha256"] != plain["trajectory_sha256"]
    assert not (tmp_path / "zenoh" / "checkpoint.pkl").exists()  # an ended run's is removed
    straight = (tmp_path / "local" / "trajectory.csv").read_bytes()
    for how in ("processes", "inprocess"):
        out = tmp_path / f"cut-{how}"
        cut = run(cfg, str(out), pack=10, should_stop=(out / "checkpoint.pkl").exists)
        assert cut["reason"] == "interrupted" and 50 <= cut["steps"] < 300
        head = checkpoint.header(str(out))
        # the stop comes a few steps after the first checkpoint (maybe past a second)
        assert head["mode"] == checkpoint.PROCESSES and head["step"] % 50 == 0
        assert 50 <= head["step"] <= cut["steps"]
        assert not list(out.glob("checkpoint.*.part"))  # the shares are in the file
        assert processes_mentioning(str(out)) == []
        if how == "processes":
            with pytest.raises(checkpoint.CheckpointError, match="other hosts"):
                run(cfg, str(out), pack=20, resume=True)
            again = run(cfg, str(out), pack=10, resume=True)
            # the first session's process logs are kept beside the second's
            assert (out / "logs.1" / "world.log").exists() and (out / "logs" / "world.log").exists()
        else:
            again = run_inprocess(head["config"], str(out), resume=True, split_hosts=True)
        assert again["resumed"] == 1 and again["steps"] == 300 and again["completed"]
        assert (out / "trajectory.csv").read_bytes() == straight
        assert not (out / "checkpoint.pkl").exists()
    assert processes_mentioning(str(tmp_path)) == []


def test_smartswarm_run_interrupted_resumes_as_processes(tmp_path):
    """``smartswarm run --checkpoint-every S`` as processes over two linked routers, Ctrl-C
    after a checkpoint, then ``smartswarm run --resume DIR``: the run goes on as processes
    from the checkpoint (on one embedded router: the first session's are gone) and ends with
    the trajectory of the in-process run straight through."""
    out = tmp_path / "run"
    args = ["--workers", "6", "--guides", "4", "--max-time", "400", "--checkpoint-every", "10",
            "--quiet"]
    sup = subprocess.Popen([sys.executable, "-m", "deploy", "run", "clover-50", *args,
                            "--routers", "2", "--out", str(out)], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: (out / "checkpoint.pkl").exists(), 120, "the first checkpoint")
    finally:
        _interrupt(sup)
    # a host left by its launcher notices within a poll that its supervisor is gone
    wait_for(lambda: processes_mentioning(str(out)) == [], 10, "every child to exit")
    r = subprocess.run([sys.executable, "-m", "deploy", "run", "--resume", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert "robots on 10 host process(es), resumed at" in r.stdout, r.stdout + r.stderr
    resumed = json.load(open(out / "summary.json"))
    local = subprocess.run([sys.executable, "-m", "deploy", "run", "clover-50", *args,
                            "--inprocess", "--out", str(tmp_path / "local")],
                           capture_output=True, text=True, timeout=300)
    assert r.returncode == local.returncode, r.stdout + r.stderr  # the same ending
    straight = json.load(open(tmp_path / "local" / "summary.json"))
    assert resumed["resumed"] == 1 and resumed["steps"] == straight["steps"] == 4000
    assert resumed["trajectory_sha256"] == straight["trajectory_sha256"]
    assert processes_mentioning(str(tmp_path)) == []


def test_sigkill_one_robot_then_sigint_supervisor(tmp_path):
    out = tmp_path / "run"
    sup = subprocess.Popen(
        [sys.executable, "-m", "deploy", "run", "--script", PROBE, "--workers", "12",
         "--max-time", "100000", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        traj = out / "trajectory.csv"
        wait_for(lambda: traj.exists() and traj.stat().st_size > 10_000, 90, "the run to step")

        def host3():
            return [p for p in processes_mentioning(str(out))
                    if _after(cmdline(p), "--host") == "h3"]
        (victim,) = wait_for(host3, 10, "host h3's process")
        os.kill(victim, signal.SIGKILL)
        events = out / "events.jsonl"
        wait_for(lambda: '"kind":"lost"' in events.read_text(), 30, "the world to declare robot 3 lost")
        size = traj.stat().st_size
        wait_for(lambda: traj.stat().st_size > size + 5000, 30, "the run to go on without robot 3")
        _interrupt(sup)
    finally:
        if sup.poll() is None:
            sup.kill()
            sup.communicate()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reason"] == "interrupted" and summary["lost"] == [3]
    # The recording was flushed: the last recorded step is the run's final step.
    assert int(pd.read_csv(traj).step.max()) == summary["steps"]
    wait_for(lambda: processes_mentioning(str(out)) == [], 10, "every child to exit")


def test_host_failing_at_startup_stops_the_run(tmp_path):
    cfg = probe_config(n=3)
    cfg["robots"][1]["script"] = "no.such.module:Script"  # this host cannot load its script
    summary = run(cfg, str(tmp_path), startup_timeout=60)
    assert not summary["completed"] and "host h1 exited with code 2" in summary["reason"]
    assert summary["wall_seconds"] < 30  # stopped, not left waiting for the startup timeout
    assert "no.such.module" in (tmp_path / "logs" / "h1.log").read_text()
    assert processes_mentioning(str(tmp_path)) == []


def _late_host(tmp_path, script: str, role: str) -> tuple[dict, list[dict]]:
    """3 robots for 3 s, a deadline of 0.4 s and lost after 3 misses, robot 2 with ``role``
    (tests/integration/``script``); the summary and the events."""
    cfg = probe_config(n=3, max_time=3.0)
    cfg["world"].update(deadline=0.4, misses_lost=3)
    for r in cfg["robots"]:
        r["script"] = os.path.join(os.path.dirname(PROBE), script)
    cfg["robots"][2]["role"] = role
    summary = run(cfg, str(tmp_path))
    return summary, [json.loads(line) for line in open(tmp_path / "events.jsonl")]


def test_missed_deadlines_are_reported_then_the_host_is_lost(tmp_path):
    summary, events = _late_host(tmp_path, "sleeper.py", "sleeper")
    missed = [e["step"] for e in events if e["kind"] == "deadline_missed"]
    assert missed == [5, 6, 7]  # three in a row, then the host counts as lost
    assert [e["robot"] for e in events if e["kind"] == "lost"] == [2]
    assert summary["completed"] and summary["steps"] == 30 and summary["lost"] == [2]
    wait_for(lambda: processes_mentioning(str(tmp_path)) == [], 10, "every child to exit")


def test_a_host_that_slows_down_is_late_twice_then_waited_for(tmp_path):
    """Steps of 1 s against a 0.4 s deadline: the first two are missed; the late answers tell
    the world how slow the host has become, the deadline grows to twice that, and the host is
    not declared lost (three misses in a row would). What the late answers report (the
    slow robot's status of those steps) is recorded at their steps all the same."""
    summary, events = _late_host(tmp_path, "slowdown.py", "slow")
    assert [e["step"] for e in events if e["kind"] == "deadline_missed"] == [5, 6]
    slow = [(e["step"], e["slow"]) for e in events if e["kind"] == "status" and "slow" in e]
    assert slow == [(k, k) for k in range(5, 13)]
    assert summary["completed"] and summary["lost"] == [] and summary["steps"] == 30
    wait_for(lambda: processes_mentioning(str(tmp_path)) == [], 10, "every child to exit")


def test_external_router_carries_the_run(tmp_path):
    from runtime.platform.transport import Transport, free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Transport.router(endpoint) as router:
        seen = router.subscribe("smartswarm/*/progress")
        summary = run(probe_config(n=3, max_time=2.0), str(tmp_path), router=endpoint)
        assert summary["completed"] and summary["steps"] == 20
        assert seen.recv(timeout=5) is not None  # the run's traffic went through our router
    assert json.loads((tmp_path / "config.json").read_text())["zenoh"]["connect"] == endpoint
    assert processes_mentioning(str(tmp_path)) == []


def test_children_exit_when_the_supervisor_is_killed(tmp_path):
    out = tmp_path / "run"
    sup = subprocess.Popen(
        [sys.executable, "-m", "deploy", "run", "--script", PROBE, "--workers", "4",
         "--max-time", "100000", "--out", str(out), "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        traj = out / "trajectory.csv"
        wait_for(lambda: traj.exists() and traj.stat().st_size > 5_000, 90, "the run to step")
        sup.kill()  # SIGKILL: no cleanup by the supervisor; the children must notice
        sup.wait(timeout=10)
        wait_for(lambda: processes_mentioning(str(out)) == [], 30, "the orphans to exit")
    finally:
        if sup.poll() is None:
            sup.kill()
            sup.wait()
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["completed"] and summary["reason"] == "supervisor gone"


def test_packed_hosts_route_dense_swarms(tmp_path):
    """200 robots that all hear each other, 100 per host: each host routes 19,900 neighbour
    rows a step from the world's state (and a packet's copy per receiver would be 100)."""
    cfg = probe_config(n=200, max_time=0.5, rng_range=4.0)
    cfg["world"]["record_every"] = 5
    summary = run(cfg, str(tmp_path), pack=100)
    assert summary["completed"] and summary["steps"] == 5 and summary["lost"] == []
    assert summary["deadline_misses"] == 0
    assert processes_mentioning(str(tmp_path)) == []


def test_garbage_on_the_tick_key_is_counted_and_dropped(tmp_path):
    """Anyone on the router can publish on the shared ``tick`` key: every host drops what is
    not sealed with the run's secret, says so in its log, counts it in the summary, and the
    run goes on to the same trajectory."""
    import threading

    from runtime.platform.transport import Transport, free_port

    cfg = {**probe_config(n=3, max_time=3.0), "run": "rgarbage"}
    clean = run_inprocess(cfg, str(tmp_path / "clean"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    done = threading.Event()
    sent = [0]
    with Transport.router(endpoint) as router:
        def spam() -> None:
            while not done.wait(0.02):
                for junk in (b"\xc1", b"\x93\x01\x02\x03", b"\x81\xa1v\x01"):
                    router.put("smartswarm/rgarbage/tick", junk)
                    sent[0] += 1

        spammer = threading.Thread(target=spam, daemon=True)
        spammer.start()
        try:
            summary = run(cfg, str(tmp_path / "run"), router=endpoint)
        finally:
            done.set()
            spammer.join(timeout=5)
    assert sent[0] > 0
    assert summary["completed"] and summary["steps"] == 30 and summary["lost"] == []
    assert summary["trajectory_sha256"] == clean["trajectory_sha256"]
    logs = [(tmp_path / "run" / "logs" / f"h{i}.log").read_text() for i in range(3)]
    assert all("dropped unauthenticated tick" in log for log in logs)
    assert summary["rejected"]["tick"]["unauthenticated"] > 0
    assert processes_mentioning(str(tmp_path)) == []


def test_sigint_stops_a_run_started_with_sigint_ignored(tmp_path):
    """A shell's background job inherits SIGINT ignored; `kill -INT` must still stop the run
    cleanly (exit 130, summary written, no child left)."""
    out = tmp_path / "run"
    sup = subprocess.Popen(
        [sys.executable, "-m", "deploy", "run", "--script", PROBE, "--workers", "3",
         "--max-time", "100000", "--out", str(out), "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        traj = out / "trajectory.csv"
        wait_for(lambda: traj.exists() and traj.stat().st_size > 2_000, 90, "the run to step")
        _interrupt(sup)
    finally:
        if sup.poll() is None:
            sup.kill()
            sup.communicate()
    assert json.loads((out / "summary.json").read_text())["reason"] == "interrupted"
    wait_for(lambda: processes_mentioning(str(out)) == [], 10, "every child to exit")
