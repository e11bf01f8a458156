"""WorldCore and the in-process driver: determinism, recording, lost hosts, finishing."""
import json
import os

import numpy as np
import pandas as pd
import pytest

from runtime.platform import wire
from runtime.platform.hostcore import HostCore
from world.config import ConfigError, resolve
from world.core import WorldCore
from world.inprocess import run_inprocess
from world.recording import Recorder, trajectory_sha256

FINISHER = os.path.join(os.path.dirname(__file__), "finisher.py")


def test_same_seed_same_trajectory_and_packing_does_not_matter(config, make_config, tmp_path):
    a = run_inprocess(config, str(tmp_path / "a"))
    b = run_inprocess(config, str(tmp_path / "b"))
    packed = run_inprocess(resolve(config, pack=5), str(tmp_path / "c"), split_hosts=True)
    single = run_inprocess(config, str(tmp_path / "e"), split_hosts=True)  # a host per robot
    assert a["trajectory_sha256"] == b["trajectory_sha256"] == packed["trajectory_sha256"] \
        == single["trajectory_sha256"]
    other = run_inprocess(make_config(seed=2), str(tmp_path / "d"))
    assert other["trajectory_sha256"] != a["trajectory_sha256"]


def test_lossy_noisy_radio_does_not_depend_on_packing(config, tmp_path):
    """Loss and range noise are drawn per edge from (seed, step, receiver, sender): a host
    that routes only its robots draws what one routing every robot would."""
    noisy = {**config, "world": {**config.get("world", {}), "loss": 0.3, "range_noise": 0.05}}
    one = run_inprocess(noisy, str(tmp_path / "a"))
    split = run_inprocess(resolve(noisy, pack=5), str(tmp_path / "b"), split_hosts=True)
    clean = run_inprocess(config, str(tmp_path / "c"))
    assert one["trajectory_sha256"] == split["trajectory_sha256"] != clean["trajectory_sha256"]


def test_recording_files(config, tmp_path):
    s = run_inprocess(config, str(tmp_path))
    assert s["completed"] and s["reason"] == "max_time" and s["steps"] == 100
    traj = pd.read_csv(tmp_path / "trajectory.csv")
    assert list(traj.columns) == ["step", "time", "id", "x", "y", "theta"]
    assert sorted(traj.step.unique()) == list(range(101))  # record_every 1, plus the final pose
    robots = pd.read_csv(tmp_path / "robots.csv")
    assert robots.id.tolist() == list(range(12)) and set(robots.host) == {f"h{i}" for i in range(12)}
    events = [json.loads(line) for line in open(tmp_path / "events.jsonl")]
    assert {"step": 0, "time": 0.0, "robot": 0, "kind": "status", "state": "aggregating"} in events
    assert json.load(open(tmp_path / "summary.json"))["trajectory_sha256"] == trajectory_sha256(str(tmp_path))
    assert json.load(open(tmp_path / "config.json"))["robots"][3]["id"] == 3
    # The aggregation pulls robots together: the spread shrinks.
    first, last = traj[traj.step == 0], traj[traj.step == 100]
    assert np.std(last.x) + np.std(last.y) < np.std(first.x) + np.std(first.y)


def _hosts(cfg):
    from world.inprocess import inprocess_hosts

    return inprocess_hosts(cfg, split_hosts=True)[1]


def test_localization_only_for_robots_that_have_it(config):
    cfg = resolve(config)
    core, hosts = WorldCore(cfg), _hosts(cfg)
    state = core.state()
    assert not np.isnan(hosts["h0"].view(state).pose).any()  # robot 0 has localization
    assert np.isnan(hosts["h1"].view(state).pose).all()


def _started(cfg, tmp_path):
    """A recorded core, its started hosts by name, and ``act(name)``: that host's answer to
    the core's current state."""
    rec = Recorder(str(tmp_path), cfg)
    core = WorldCore(cfg, rec)
    hosts = _hosts(cfg)
    for h in hosts.values():
        h.start()

    def act(name):
        return hosts[name].step(hosts[name].view(core.state()))
    return rec, core, hosts, act


def test_missed_deadline_zero_command_and_lost_host(config, tmp_path):
    cfg = resolve(config, pack=6)
    rec, core, hosts, act = _started(cfg, tmp_path)
    for _ in range(5):
        core.apply({n: act(n) for n in core.live_hosts()})
    before = core.physics.xy.copy()
    core.apply({"h0": act("h0"), "h1": None})
    # h1's robots got a zero command: only contacts could move them, and they do not touch.
    h1 = cfg["hosts"][1]["robots"]
    assert len(h1) == 6
    assert np.allclose(core.physics.xy[h1], before[h1], atol=1e-9)
    assert len(core.state().send) == 6  # h1 sent nothing
    lost = core.mark_lost("h1", "test")
    assert lost == h1
    assert core.live_hosts() == ["h0"]
    state = core.state()
    assert state.dead == lost and hosts["h1"].lost(state) and not hosts["h0"].lost(state)
    core.apply({"h0": act("h0")})
    nbrs = hosts["h0"].view(core.state()).nbr_ids
    assert len(nbrs) and not set(nbrs.tolist()) & set(lost)  # lost robots are not perceived
    rec.close()
    kinds = [json.loads(line)["kind"] for line in open(tmp_path / "events.jsonl")]
    assert "deadline_missed" in kinds and kinds.count("lost") == 6


def test_a_late_act_s_reports_are_recorded_at_its_step(config, tmp_path):
    """A host's act that missed its deadline and comes later: its robots held still that
    step, but the status changes it reports happened and are recorded at their step, once."""
    cfg = resolve(config, pack=6)
    rec, core, hosts, act = _started(cfg, tmp_path)
    for _ in range(5):
        core.apply({n: act(n) for n in core.live_hosts()})
    vm = hosts["h1"].vms[0]
    vm.robot.status["probe"] = "late"
    on_time, late = act("h0"), act("h1")
    core.apply({"h0": on_time, "h1": None})
    assert not core.late(on_time)                  # not missed: nothing to record again
    assert core.late(late) and not core.late(late)
    core.apply({n: act(n) for n in core.live_hosts()})
    rec.close()
    events = [json.loads(line) for line in open(tmp_path / "events.jsonl")]
    probe = [e for e in events if e.get("probe") == "late"]
    assert probe == [{"step": 5, "time": pytest.approx(0.5), "robot": vm.id, "kind": "status",
                      "probe": "late"}]
    assert [e["step"] for e in events if e["kind"] == "deadline_missed"] == [5]


def test_finish_roles_end_the_run(make_config, tmp_path):
    cfg = make_config(n=4, max_time=100.0)
    for r in cfg["robots"]:
        r["script"] = FINISHER
        r["role"] = "guide" if r["id"] == 3 else "worker"
    cfg["finish_roles"] = ["guide"]
    s = run_inprocess(cfg, str(tmp_path))
    assert s["completed"] and s["reason"] == "done" and s["steps"] == 4  # finishes in step 3
    assert not s["degraded"]
    # a finisher that ends short of its task: the run completes, degraded, and says why
    cfg["robots"][3]["params"] = {**cfg["robots"][3].get("params", {}), "reason": "goal missed"}
    s = run_inprocess(cfg, str(tmp_path / "short"))
    assert s["completed"] and s["degraded"] and s["reason"] == "done; robot 3: goal missed"
    cfg["finish_roles"] = ["none"]  # no robot has that role: only the clock ends the run
    for r in cfg["robots"]:
        r["script"] = "agents.examples.aggregate:Aggregate"
    s = run_inprocess({**cfg, "max_time": 1.0}, str(tmp_path / "b"))
    assert s["completed"] and s["reason"] == "max_time" and s["steps"] == 10


@pytest.mark.parametrize("finish_roles, frames", [(["guide"], [0, 2, 5]), ([], [0, 1, 2, 5])])
def test_status_changes_of_the_finishing_roles_record_frames(make_config, tmp_path, finish_roles,
                                                            frames):
    """A guide's status change records a frame (the metrics' exact times); a worker's is an
    event only, unless no role finishes the run."""
    cfg = make_config(n=2, record_every=1000)
    cfg["robots"][1]["role"] = "guide"
    cfg = resolve({**cfg, "finish_roles": finish_roles}, pack=2)
    rec = Recorder(str(tmp_path), cfg)
    core = WorldCore(cfg, rec)
    ids = np.array([0, 1], np.int32)
    status = {1: [{"mode": "loose"}, None], 2: [None, {"state": "shaping"}]}
    for t in range(5):
        core.apply({"h0": wire.ActBatch(t, "h0", ids, np.zeros((2, 2), np.float32), [None, None],
                                        status.get(t, [None, None]))})
    core.record()
    rec.close()
    traj = pd.read_csv(tmp_path / "trajectory.csv")
    assert sorted(traj.step.unique()) == frames
    events = [json.loads(line) for line in open(tmp_path / "events.jsonl")]
    assert [(e["step"], e["robot"]) for e in events if e["kind"] == "status"] == [(1, 0), (2, 1)]


def test_wire_round_trip_gives_identical_values(config):
    cfg = resolve(config, pack=12)
    core, host = WorldCore(cfg), _hosts(cfg)["h0"]
    for h in (host,):
        h.start()
    core.apply({"h0": host.step(host.view(core.state()))})  # some packets in the state
    b = host.view(core.state())
    t = host.view(wire.decode_state(wire.encode_state(core.state())))
    assert len(b.packets) and t.packets == b.packets
    for f in ("ids", "pose", "nbr_off", "nbr_ids", "nbr_dist", "nbr_azi", "inbox_off", "inbox_idx"):
        x, y = getattr(t, f), getattr(b, f)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f


@pytest.mark.parametrize("field,value,match", [
    ("world", {"model": "tank"}, "world.model"),
    ("world", {"loss": 1.5}, "world.loss"),
    ("world", {"speed": 1}, "world.speed"),
    ("max_time", -1, "max_time"),
    ("robots", [], "robots"),
    ("clock", "wallclock", "clock: 'wallclock'; accepted: lockstep, realtime"),
])
def test_bad_config_fields_are_named(config, field, value, match):
    with pytest.raises(ConfigError, match=match):
        resolve({**config, field: value})


def test_all_robots_lost_is_not_done(config):
    core = WorldCore(resolve(config, pack=6))
    core.mark_lost("h0", "test")
    assert core.finished() is None
    core.mark_lost("h1", "test")
    assert core.finished() == (False, "lost robots")


def test_inprocess_swarm_cleans_up_after_an_error(config):
    """The scratch recording is removed and every host core stopped, also when the block
    raises (the bench and ``run_inprocess`` share this set-up)."""
    from world.inprocess import inprocess_swarm, lockstep

    with pytest.raises(RuntimeError, match="stop here"):
        with inprocess_swarm(resolve(config)) as (core, hosts, recorder):
            lockstep(core, hosts)
            out = recorder.out_dir
            assert os.path.isdir(out) and all(h.started for h in hosts.values())
            raise RuntimeError("stop here")
    assert not os.path.exists(out)
    assert not any(h.started for h in hosts.values())
