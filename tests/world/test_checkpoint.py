"""Checkpoints (world/checkpoint.py): a run interrupted and resumed in a new process is the run
that went straight through, and the distributed world's physics-only round trip gives the
same trajectory as the in-process run's whole-state one."""
import json
import os
import pickle
import subprocess
import sys

import pytest

from world import checkpoint
from world.checkpoint import CheckpointError, roundtrip_physics
from world.config import ConfigError, resolve
from world.inprocess import inprocess_swarm, lockstep, resumable, run_inprocess
from world.recording import trajectory_sha256

# 30 robots in 3 m x 3 m (tests/world/meet.py): a dense pushing cluster, in contact at every
# checkpoint, whose moves depend on its stigmergy, barrier and broadcasts
EVERY = 5.0
MEET = os.path.join(os.path.dirname(__file__), "meet.py")


def _meet(make_config, **kw):
    cfg = make_config(n=30, max_time=30.0, checkpoint_every=EVERY, **kw)
    for r in cfg["robots"]:
        r.update(script=MEET, params={"n": 30})
    return cfg


@pytest.fixture
def cfg(make_config):
    return _meet(make_config)


def _events(path):
    # overrun events time a step on the wall clock: they are not part of the run's outcome
    return [e for e in map(json.loads, open(path)) if e["kind"] != "overrun"]


def _stop_after(steps):
    n = [0]

    def stop():
        n[0] += 1
        return n[0] > steps
    return stop


def test_a_run_interrupted_and_resumed_in_a_new_process_is_the_run_straight_through(cfg, tmp_path):
    straight = run_inprocess(cfg, str(tmp_path / "a"))
    cut = run_inprocess(cfg, str(tmp_path / "b"), should_stop=_stop_after(180))
    assert cut["reason"] == "interrupted" and cut["steps"] == 180
    assert pickle.load(open(tmp_path / "b" / checkpoint.FILE, "rb"))["step"] == 150
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "run", "--resume", str(tmp_path / "b"),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert "resumed at 15.0 s (step 150)" in r.stdout, r.stdout + r.stderr
    resumed = json.load(open(tmp_path / "b" / "summary.json"))
    assert resumed["resumed"] == 1 and "resumed" not in straight
    # an ended run's checkpoint is removed; an interrupted one's was kept (it was resumed)
    assert not (tmp_path / "a" / checkpoint.FILE).exists()
    assert not (tmp_path / "b" / checkpoint.FILE).exists()
    assert resumed["steps"] == straight["steps"] == 300
    assert resumed["trajectory_sha256"] == straight["trajectory_sha256"]
    assert (tmp_path / "a" / "trajectory.csv").read_bytes() == (tmp_path / "b" / "trajectory.csv").read_bytes()
    assert _events(tmp_path / "a" / "events.jsonl") == _events(tmp_path / "b" / "events.jsonl")
    assert resumed["wall_seconds"] > cut["wall_seconds"] * 0.5  # both sessions counted
    # The round trip is not the identity here (contacts at every checkpoint), so a resume
    # that skipped it, or ran from another step, would differ.
    plain = run_inprocess({**cfg, "world": {**cfg["world"], "checkpoint_every": 0.0}},
                          str(tmp_path / "plain"))
    assert plain["trajectory_sha256"] != straight["trajectory_sha256"]


def test_the_distributed_worlds_physics_round_trip_gives_the_inprocess_trajectory(cfg, tmp_path):
    whole = run_inprocess(cfg, str(tmp_path / "a"))
    # world/world.py's loop: the hosts are other processes, only the physics goes round
    with inprocess_swarm(resolve(cfg), str(tmp_path / "b")) as (core, hosts, recorder):
        while core.finished() is None:
            lockstep(core, hosts)
            if core.checkpoint_due():
                roundtrip_physics(core)
        core.record()
    assert not os.path.exists(tmp_path / "b" / checkpoint.FILE)
    assert trajectory_sha256(str(tmp_path / "b")) == whole["trajectory_sha256"]


def test_a_distributed_checkpoint_is_its_hosts_shares_and_the_world_core(cfg, tmp_path):
    """save_part / save_distributed (what the host processes and the world write at a
    checkpoint step, here with the hosts in this process): one file holding the world core
    and every share as its host pickled it, read whole by ``load`` (as an in-process
    checkpoint), or in part: the world core without unpickling a share, one host's core. A
    share missing or of another step writes nothing."""
    out = str(tmp_path / "d")
    resolved = resolve(cfg, pack=10)
    with inprocess_swarm(resolved, out, split_hosts=True) as (core, hosts, _):
        lockstep(core, hosts)
        while not core.checkpoint_due():
            lockstep(core, hosts)
        assert core.t == 50 and sorted(hosts) == ["h0", "h1", "h2"]
        names = sorted(hosts)
        for name in names[:2]:
            checkpoint.save_part(out, name, core.t, hosts[name], cpu=1.0)
        assert "host h2's share" in checkpoint.save_distributed(
            out, core, names, wall=1.0, cpu=0.5, resumed=0)
        checkpoint.save_part(out, "h2", core.t - 10, hosts["h2"], cpu=1.0)
        assert "host h2's share is of step 40, not 50" in checkpoint.save_distributed(
            out, core, names, wall=1.0, cpu=0.5, resumed=0)
        assert not os.path.exists(os.path.join(out, checkpoint.FILE))
        checkpoint.save_part(out, "h2", core.t, hosts["h2"], cpu=1.0)
        assert checkpoint.save_distributed(out, core, names, wall=1.0, cpu=0.5, resumed=0) is None
        ids = {n: h.ids.tolist() for n, h in hosts.items()}
    assert not [f for f in os.listdir(out) if f.endswith(".part")]
    head = checkpoint.header(out)
    assert head["mode"] == checkpoint.PROCESSES and head["step"] == 50 and head["cpu"] == 3.5
    _, world_core = checkpoint.load_core(out)
    assert world_core.t == 50 and world_core.recorder is None
    assert checkpoint.load_host(out, "h1").ids.tolist() == ids["h1"]
    with pytest.raises(CheckpointError, match="no host 'h9'; accepted: h0, h1, h2"):
        checkpoint.load_host(out, "h9")
    _, _, whole = checkpoint.load(out)
    assert {n: h.ids.tolist() for n, h in whole.items()} == ids
    # and it goes on in this process, its hosts kept apart, as the run straight through
    straight = run_inprocess(resolved, str(tmp_path / "s"), split_hosts=True)
    again = run_inprocess(resolved, out, resume=True, split_hosts=True)
    assert again["resumed"] == 1 and again["trajectory_sha256"] == straight["trajectory_sha256"]


def test_resume_only_the_same_run_and_a_sweep_knows_which(cfg, make_config, tmp_path):
    out = str(tmp_path / "r")
    run_inprocess(cfg, out, should_stop=_stop_after(120))
    assert resumable(cfg, out)
    other = _meet(make_config, seed=2)
    assert not resumable(other, out)
    with pytest.raises(CheckpointError, match="another run"):
        run_inprocess(other, out, resume=True)
    # a fresh run in the dir removes the old checkpoint (it writes its own)
    run_inprocess({**other, "max_time": 2.0}, out)
    assert not os.path.exists(os.path.join(out, checkpoint.FILE))
    assert not resumable(cfg, str(tmp_path / "nothing"))


def _edit_header(path, **fields):
    with open(path, "rb") as f:
        head = pickle.load(f)
        rest = f.read()
    for k, v in fields.items():
        head[k] = v(head) if callable(v) else v
    with open(path, "wb") as f:
        pickle.dump(head, f)
        f.write(rest)


def test_a_checkpoint_of_other_library_versions_is_refused(cfg, tmp_path):
    out = tmp_path / "v"
    run_inprocess(cfg, str(out), should_stop=_stop_after(60))
    _edit_header(out / checkpoint.FILE, versions=lambda h: {**h["versions"], "pymunk": "0.0.1"})
    with pytest.raises(CheckpointError, match=r"pymunk 0\.0\.1 \(here"):
        run_inprocess(cfg, str(out), resume=True)


def test_a_run_resumed_with_other_code_says_so(cfg, tmp_path):
    out = tmp_path / "c"
    run_inprocess({**cfg, "max_time": 12.0}, str(out), should_stop=_stop_after(60))
    first = checkpoint.header(str(out))["sources"]
    assert len(first) == 1 and first[0]["files"] > 0
    _edit_header(out / checkpoint.FILE, sources=[{**first[0], "sha256": "0" * 64, "git": "earlier"}])
    s = run_inprocess({**cfg, "max_time": 12.0}, str(out), resume=True)
    assert [x["git"] for x in s["sources"]] == ["earlier", first[0]["git"]]
    # a checkpoint that does not name the code (older ones): the run's config.json does
    run_inprocess({**cfg, "max_time": 12.0}, str(out), should_stop=_stop_after(60))
    _edit_header(out / checkpoint.FILE, sources=[])
    conf = json.loads((out / "config.json").read_text())
    conf["environment"]["source"] = {**first[0], "sha256": "1" * 64, "git": "first"}
    (out / "config.json").write_text(json.dumps(conf))
    s = run_inprocess({**cfg, "max_time": 12.0}, str(out), resume=True)
    assert [x["git"] for x in s["sources"]] == ["first", first[0]["git"]]


def _one_robot(tmp_path, hook: str, body: str) -> dict:
    """A 2 s run of one robot whose script's ``hook`` (init or step) is ``body``, with
    checkpoints every second."""
    script = tmp_path / f"{hook}_script.py"
    script.write_text("from runtime import Robot, Script\n"
                      "class One(Script):\n"
                      f"    def {hook}(self, robot: Robot) -> None:\n"
                      + "".join(f"        {line}\n" for line in body.splitlines()))
    return {"max_time": 2.0, "world": {"checkpoint_every": 1.0},
            "robots": [{"id": 0, "script": str(script), "x": 0.0, "y": 0.0}]}


def test_a_script_state_that_does_not_pickle_is_named(tmp_path):
    cfg = _one_robot(tmp_path, "init", "robot.neighbors.listen('x', lambda *a: None)")
    with pytest.raises(CheckpointError, match=r"step 10: .*lambda.*accepted: scripts holding picklable"):
        run_inprocess(cfg, str(tmp_path / "out"))


def test_a_host_process_whose_share_does_not_pickle_runs_on_without_checkpoints(tmp_path):
    """As processes the same script does not end the run: the host says why it wrote no
    share, the world why it wrote no checkpoint, and the run ends as it would without."""
    from deploy.supervisor import run

    cfg = _one_robot(tmp_path, "init", "robot.neighbors.listen('x', lambda *a: None)")
    out = tmp_path / "zenoh"
    summary = run(cfg, str(out))
    assert summary["reason"] == "max_time" and summary["steps"] == 20 and summary["lost"] == []
    host = (out / "logs" / "h0.log").read_text()
    assert "host h0: no share of the checkpoint at step 10: checkpoint at step 10: the run's " \
           "state does not pickle" in host
    assert "world: no checkpoint at step 10: host h0's share:" in (out / "logs" / "world.log").read_text()
    assert not (out / checkpoint.FILE).exists()


@pytest.mark.parametrize("every, accepted", [(-1.0, ">= 0"), (0.05, "at least one step"),
                                             ("often", "number")])
def test_checkpoint_every_is_validated(make_config, every, accepted):
    with pytest.raises(ConfigError, match=rf"world\.checkpoint_every.*{accepted}"):
        resolve(make_config(checkpoint_every=every))


def test_only_a_lockstep_run_is_checkpointed(make_config):
    with pytest.raises(ConfigError, match="world.checkpoint_every: 5.0 s; accepted: 0 with "
                                          "clock 'realtime' \\(only a lockstep run"):
        resolve({**make_config(checkpoint_every=5.0), "clock": "realtime"})


def test_resume_usage_errors(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "deploy.cli", "run", *args],
                              capture_output=True, text=True, timeout=120)
    r = run("--resume", str(tmp_path))
    assert r.returncode == 2 and "no checkpoint" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run("--resume", str(tmp_path), "--seed", "3")
    assert r.returncode == 2 and "--resume: --seed given" in r.stderr
    r = run("--checkpoint-every", "0", "--inprocess")
    assert r.returncode == 2 and "--checkpoint-every" in r.stderr


def test_a_run_whose_script_raised_still_checkpoints(tmp_path):
    # the VM keeps what it needs to report an error once, not the exception's frames
    cfg = _one_robot(tmp_path, "step", "if robot.step_count == 3:\n    raise ValueError('once')")
    s = run_inprocess(cfg, str(tmp_path / "out"), should_stop=_stop_after(15))
    assert s["errors"] == 1 and s["steps"] == 15
    assert checkpoint.header(str(tmp_path / "out"))["step"] == 10
