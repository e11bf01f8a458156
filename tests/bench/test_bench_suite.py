"""Smoke tests of the bench machinery (`smartswarm bench`) on tiny scenarios.

No timed assertions: rates are only checked to be present, positive and consistent with each
other (robot-steps = steps x robots, real-time ratio = steps x dt).
"""
import json
import os
import subprocess
import sys

import pytest

from bench import measure, scenarios
from bench.scenarios import Scenario
from bench.suite import run_scenario
from deploy.cli import main

REQUIRED = ("scenario", "robots", "mode", "steps_per_second", "robot_steps_per_second",
            "realtime_factor", "pss_mb_per_robot")
ISSUE_SCENARIOS = ("clover-50-process", "clover-300-process", "clover-300-packed",
                   "clover-1000-packed", "cpprop-5000", "realtime-300")


def check_rates(rec: dict) -> None:
    for key in REQUIRED:
        assert key in rec, key
    assert rec["status"] == "ok", rec["note"]
    assert rec["steps_per_second"] > 0
    # robot-steps/s is rounded to 0.1: a slow run (a loaded machine) is off by up to 0.05
    assert rec["robot_steps_per_second"] == pytest.approx(rec["steps_per_second"] * rec["robots"],
                                                          rel=1e-3, abs=0.051)
    assert rec["realtime_factor"] == pytest.approx(rec["steps_per_second"] * scenarios.DT, rel=1e-3)
    assert rec["pss_mb_per_robot"] > 0
    assert rec["pss_mb_total"] == pytest.approx(rec["pss_mb_per_robot"] * rec["robots"], rel=1e-2)


def test_issue_scenarios_and_groups():
    names = [s.name for s in scenarios.select(["main"])]
    assert set(ISSUE_SCENARIOS) <= set(names)
    scale = scenarios.select(["scale"])
    assert sorted({s.workers for s in scale}) == list(scenarios.SCALE_COUNTS)
    assert {s.mode for s in scale} == {"process", "packed", "inprocess"}
    assert len(scenarios.select(["main", "clover-50-process", "all"])) == len(scenarios.SCENARIOS)
    with pytest.raises(scenarios.UnknownScenario, match="nope"):
        scenarios.select(["nope"])


def test_default_pack_one_host_per_core_two_in_real_time():
    assert scenarios.default_pack(1032, cores=2) == 516
    assert scenarios.default_pack(1032, cores=2, clock="realtime") == 258
    assert scenarios.default_pack(3, cores=2) == 2 and scenarios.default_pack(1, cores=2) == 1
    assert Scenario("x", "process", 10, 1).pack_size(7) == 1  # only packed mode packs


def test_inprocess_record_and_breakdown():
    rec = run_scenario(Scenario("tiny", "inprocess", 6, 2), steps=10, warmup=2)
    check_rates(rec)
    assert rec["steps"] == 10 and rec["transport_ms_per_step"] == 0.0
    parts = rec["breakdown"]["ms_per_step"]
    assert parts["world"] == pytest.approx(parts["world_physics"] + parts["world_rest"], abs=1e-2)
    assert parts["host"] == pytest.approx(parts["host_medium"] + parts["host_vm"]
                                          + parts["host_rest"], abs=1e-2)
    assert parts["host_vm"] > 0 and parts["world_physics"] > 0 and parts["codec"] > 0
    assert parts["host_medium"] > 0  # the timer wraps what the host core really calls
    assert rec["breakdown"]["host_cores"] == 1  # the whole swarm in one host core, as runs do


def test_child_inprocess_split_hosts():
    """``split_hosts`` keeps the config's packing (one host core per host of the config)."""
    from bench import child
    from bench.suite import mission_config
    from world.config import resolve

    cfg = resolve(mission_config(Scenario("tiny", "inprocess", 6, 2), 4, 1), pack=3)
    assert len(cfg["hosts"]) == 3
    split = child.inprocess(cfg, warmup=1, steps=4, split_hosts=True)
    one = child.inprocess(cfg, warmup=1, steps=4)
    assert (split["host_cores"], one["host_cores"]) == (3, 1)
    assert split["steps"] == one["steps"] == 4


def test_realtime_record():
    """A small real-time swarm (each robot process on its own 10 Hz clock) for 2 s."""
    tiny = Scenario("realtime-300", "realtime", 6, 0, mission="",
                    script="agents.examples.aggregate:Aggregate")
    rec = run_scenario(tiny, realtime_steps=20)
    check_rates(rec)
    assert rec["steps"] == 20 and rec["mode"] == "realtime"
    assert rec["steps_per_second"] == pytest.approx(10.0, rel=0.2)  # the world keeps real time
    assert rec["ready_seconds"] == rec["startup_seconds"] > 0
    assert 0.0 <= rec["missed_deadline_pct"] <= 100.0 and rec["robot_periods"] >= 6 * 15
    assert rec["target"].startswith("< 1 % missed") and isinstance(rec["target_met"], bool)


def test_process_cap_skips():
    rec = run_scenario(Scenario("big", "process", 40, 4), max_processes=10)
    assert rec["status"] == "skipped" and "--max-processes" in rec["note"]


def test_cli_json_and_list(tmp_path, monkeypatch, capsys):
    tiny = Scenario("tiny-inprocess", "inprocess", 4, 1, group="tiny")
    monkeypatch.setitem(scenarios.SCENARIOS, tiny.name, tiny)
    monkeypatch.setitem(scenarios.GROUPS, "tiny", [tiny.name, tiny.name])
    assert main(["bench", "--list"]) == 0
    assert "clover-1000-packed" in capsys.readouterr().out
    out = tmp_path / "bench.json"
    assert main(["bench", "tiny", "--steps", "10", "--warmup", "1", "--json", str(out)]) == 0
    records = json.loads(out.read_text())
    assert [r["scenario"] for r in records] == ["tiny-inprocess"]
    check_rates(records[0])
    from world.environment import environment
    assert records[0]["environment"] == environment()  # the same record as config.json's
    assert "tiny-inprocess" in capsys.readouterr().out
    assert main(["bench", "nope"]) == 2


def test_measure_process_tree():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert child.pid in measure.descendants(os.getpid())
        assert measure.pss_kib(child.pid) > 0
    finally:
        child.kill()
        child.wait()
    cpu = measure.cpu_by_class(os.getpid())
    assert cpu["main"] > 0 and set(cpu) == {"main", "zenoh", "other"}
    assert measure.pss_kib(child.pid) == 0  # gone: counted as nothing, no error



def test_pss_sampler_reads_a_few_hosts_in_turn(monkeypatch):
    # 6 hosts of 100-105 MiB and two other processes of 50: reading 2 hosts per sample
    # estimates the 6 from those read, and every host is read over three samples
    pss = {1: 100, 2: 101, 3: 102, 4: 103, 5: 104, 6: 105, 7: 50, 8: 50}
    read = []

    def fake_pss(pid):
        read.append(pid)
        return pss[pid]

    monkeypatch.setattr(measure, "pss_kib", fake_pss)
    monkeypatch.setattr(measure, "role_of", lambda pid: "host" if pid <= 6 else "other")
    s = measure.Sampler(lambda: list(pss), hosts=2)
    totals = [s.sample() for _ in range(3)]
    assert sorted(p for p in read if p <= 6) == [1, 2, 3, 4, 5, 6]
    assert read.count(7) == read.count(8) == 3
    assert totals == [round(201 * 3) + 100, round(205 * 3) + 100, round(209 * 3) + 100]
    assert s.estimated and s.peak_kib == max(totals)
    read.clear()
    everyone = measure.Sampler(lambda: list(pss))
    assert everyone.sample() == sum(pss.values()) and not everyone.estimated
    assert sorted(read) == sorted(pss)

@pytest.mark.integration
def test_process_and_packed_records():
    for mode in ("process", "packed"):
        rec = run_scenario(Scenario(f"tiny-{mode}", mode, 3, 1), steps=20, warmup=2, pack=2)
        check_rates(rec)
        assert rec["hosts"] == (4 if mode == "process" else 2)
        assert rec["startup_seconds"] > 0


@pytest.mark.parametrize("argv,field", [
    (["--robots", "0"], "--robots"),
    (["--modes", "threads"], "--modes"),
    (["--modes", "inprocess"], "--modes"),        # only with --robots: never the whole suite
    (["--steps", "x"], "--steps"),
    (["--warmup", "-1"], "--warmup"),
    (["--pack", "0"], "--pack"),
    (["--robots", "3", "--script", "nope:Nope"], "script"),
    (["--script", "agents.examples.aggregate:Aggregate"], "--script"),
    (["clover-9-process"], "clover-9-process"),
])
def test_bad_bench_input(argv, field, capsys):
    assert main(["bench", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0], err


def test_adhoc_swarm_with_a_script(tmp_path):
    out = tmp_path / "adhoc.json"
    assert main(["bench", "--robots", "3", "--modes", "inprocess", "--steps", "10",
                 "--json", str(out)]) == 0
    (rec,) = json.loads(out.read_text())
    check_rates(rec)
    assert rec["robots"] == 3 and rec["mode"] == "inprocess" and rec["group"] == "adhoc"


def test_profile_categories_from_collapsed_stacks(tmp_path):
    from bench.profile import categorize, collapsed

    assert categorize(["bench/child.py", "runtime/vm.py", "agents/worker.py", "runtime/neighbors.py"]) == "worker law"
    assert categorize(["world/core.py", "runtime/medium.py", "scipy/spatial/_kdtree.py"]) == "medium routing"
    assert categorize(["runtime/platform/host.py", "runtime/platform/wire.py", "msgpack/__init__.py"]) == "codec"
    f = tmp_path / "raw.txt"
    f.write_text("main (bench/child.py:9);WorldCore.apply (world/core.py:3);Physics.step (world/physics.py:7) 5\n"
                 "main (bench/child.py:9);WorldCore.__init__ (world/core.py:3);<module> (runtime/medium.py:1) 4\n"
                 "main (bench/child.py:9);_find_and_load (<frozen importlib._bootstrap>:1) 7\n")
    counts, funcs = collapsed([str(f)], loop_only=True)
    assert counts == {"world physics": 5}  # set-up and import samples are not part of the loop
    assert funcs == {"world/physics.py:Physics.step": 5}


def test_auction_bench_runs_the_allocation_to_its_end():
    """``python -m bench.auction``: 8 guides share the 4 clover points; every guide leaves
    bidding, with one bid each at least, well before the step cap."""
    from bench import auction

    r = auction.run(30, 8, max_steps=400)
    assert r["done"] and r["steps"] < 400
    assert r["bids"] >= 8 and r["cpu_s"] > 0
    more = auction.run(30, 8, max_steps=400, after=10)  # runs on; the auction's figures stay
    assert (more["steps"], more["bids"], more["done"]) == (r["steps"], r["bids"], True)


def test_auction_bench_compares_the_two_allocations():
    """``--allocation``: by consensus each of the 8 guides puts one row; the auction bids more
    often (8 guides on 4 repeated clover points)."""
    from bench import auction

    cons = auction.run(30, 8, max_steps=400, allocation="consensus")
    auc = auction.run(30, 8, max_steps=400, allocation="auction")
    assert cons["done"] and auc["done"]
    assert cons["bids"] == 8 and auc["bids"] > 8
    assert cons["steps"] < auc["steps"]


def test_flood_bench_counts_what_the_stigmergy_sends_and_hears(capsys):
    """``python -m bench.flood``: in a 54-robot swarm's first steps the stigmergy sends the
    CPs (stigmergy 1), the guides' allocation rows (3) and the allocation barrier, and the
    merges name their keys; counts are per step."""
    from bench import flood

    r = flood.run(50, 4, warmup=0, steps=10)
    assert r["packets_sent"] > 0 and r["packets_in"] >= r["packets_sent"]
    assert r["cpu_ms_per_robot_step"] > 0
    assert {"1", "3", "!bar:s0.allocated"} <= set(r["items_sent"])
    assert {"1 mod", "3 c0/"} <= set(r["merges"])
    assert any(k.startswith("!bar:s0.allocated ") for k in r["merges"])
    assert sum(r["phases"].values()) == 4
    # every item queued has its cause (no "other"), and the causes cover what was sent
    assert set(r["items_by_cause"]) <= set(flood.CAUSES) and "own put" in r["items_by_cause"]
    assert sum(r["items_by_cause"].values()) >= sum(r["items_sent"].values())
    assert flood.main(["50", "4", "--warmup", "0", "--steps", "2"]) == 0
    assert capsys.readouterr().out.startswith("50+4, steps 0-2, per step: CPU")
    with pytest.raises(SystemExit):
        flood.main(["50"])
    assert "WORKERS GUIDES: expected both, or --from DIR" in capsys.readouterr().err


def test_flood_bench_from_a_checkpoint_leaves_the_run_alone(tmp_path, capsys):
    """``python -m bench.flood --from DIR``: the traffic from a run's checkpoint on (its
    swarm, its step), recorded elsewhere: the run's own files are not touched."""
    import io

    from bench import flood, formed

    out = tmp_path / "run"
    n = [0]

    def stop():
        n[0] += 1
        return n[0] > 120  # past the checkpoint at step 100

    formed.run(6, 4, 2000.0, every=1e9, out=io.StringIO(), stop=stop, out_dir=str(out),
               checkpoint_every=10.0)
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    r = flood.run_from(str(out), warmup=0, steps=3)
    assert r["robots"] == 10 and r["step"] == 100 and r["cpu_s"] > 0
    assert set(r["items_by_cause"]) <= set(flood.CAUSES)
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    assert flood.main(["--from", str(out), "--warmup", "1", "--steps", "2"]) == 0
    assert capsys.readouterr().out.startswith(f"{out}: 10 robots, steps 101-103, per step: CPU")
    with pytest.raises(SystemExit):
        flood.main(["--from", str(tmp_path / "none")])
    assert "--from: " in capsys.readouterr().err
    with pytest.raises(SystemExit):
        flood.main(["6", "4", "--from", str(out)])
    assert "accepted: --from DIR without WORKERS GUIDES" in capsys.readouterr().err


def test_formed_bench_stops_on_the_step_the_shape_is_formed(capsys):
    """``python -m bench.formed``: a small clover run in-process until every guide is in
    movement; the run stops there (movement lasted one step), and says so; a time limit the
    shape cannot be formed within is reported, with exit code 1."""
    import io

    from bench import formed

    log = io.StringIO()
    r = formed.run(6, 4, max_time=2000.0, every=1e9, out=log)
    assert r["formed"] and r["robots"] == 10 and r["steps"] > 0 and r["wall_seconds"] > 0
    assert r["states"]["shaping"] > 0 and r["states"]["movement"] <= 0.1 + 1e-9
    assert log.getvalue().startswith("  wall ")  # the first progress line
    stopped = formed.run(6, 4, max_time=2000.0, every=1e9, out=io.StringIO(), stop=lambda: True)
    assert not stopped["formed"] and stopped["steps"] == 0 and stopped["reason"] == "interrupted"
    assert formed.main(["6", "4", "--max-time", "5"]) == 1
    assert "NOT formed within 5 simulated s" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        formed.main(["6", "4", "--every", "0"])
    assert "--every: 0; accepted: a number > 0" in capsys.readouterr().err


def test_formed_bench_packed_forms_at_the_in_process_step(tmp_path, capsys):
    """``--mode packed``: the same clover as processes (the world, two hosts, an embedded
    zenoh router) in lockstep forms its shape on the step the in-process run does (the
    step read from the recorded guide states, not from the progress message that showed
    it); the run is stopped there with every child process gone, and a stop asked before
    the start ends it too. Checkpointed (the hosts' shares and the world's core), a packed
    run stopped early goes on from its checkpoint to the same step."""
    import io

    from bench import formed

    inproc = formed.run(6, 4, 2000.0, every=1e9, out=io.StringIO())
    out = str(tmp_path / "p")
    r = formed.run(6, 4, 2000.0, every=1e9, out=io.StringIO(), out_dir=out, mode="packed")
    assert r["formed"] and r["mode"] == "packed" and r["hosts"] == 2 and r["pack"] == 5
    assert r["steps"] == inproc["steps"] and r["sim_seconds"] == pytest.approx(inproc["sim_seconds"])
    assert r["reason"] == "interrupted" and r["cpu_seconds"] > 0 and r["wall_seconds"] > 0
    # a late host is waited for (its robots would hold still and the runs part otherwise)
    assert r["deadline_misses"] == 0
    with open(os.path.join(out, "config.json")) as f:
        assert json.load(f)["world"]["deadline"] == formed.PACKED_DEADLINE
    # the world stopped at the formed step or past it (when the stop reaches it is timing)
    assert r["states"]["movement"] is not None and r["states"]["movement"] >= 0
    assert measure.descendants(os.getpid()) == []
    log = io.StringIO()
    assert formed.run(6, 4, 2000.0, every=1e9, out=log, out_dir=out, mode="packed") == r
    assert "formed before" in log.getvalue()
    # the in-process figures of the same DIR are not the packed ones
    again = formed.run(6, 4, 2000.0, every=1e9, out=io.StringIO(), out_dir=out, stop=lambda: True)
    assert not again["formed"] and again["mode"] == "inprocess"
    stopped = formed.run(6, 4, 2000.0, every=1e9, out=io.StringIO(), stop=lambda: True,
                         mode="packed")
    assert not stopped["formed"] and stopped["reason"] == "interrupted"
    assert measure.descendants(os.getpid()) == []
    # stopped past its first checkpoint, the packed run goes on from it to the same step
    cut = str(tmp_path / "c")
    first = formed.run(6, 4, 2000.0, every=1e9, out=io.StringIO(), out_dir=cut, mode="packed",
                       checkpoint_every=10.0,
                       stop=lambda: os.path.exists(os.path.join(cut, "checkpoint.pkl")))
    assert not first["formed"] and 100 <= first["steps"] < inproc["steps"]
    log = io.StringIO()
    again = formed.run(6, 4, 2000.0, every=1e9, out=log, out_dir=cut, mode="packed",
                       checkpoint_every=10.0)
    assert "resuming" in log.getvalue() and again["formed"] and again["resumed"] == 1
    assert again["steps"] == inproc["steps"] and again["cpu_seconds"] > 0
    assert measure.descendants(os.getpid()) == []
    with pytest.raises(ValueError, match="mode: 'lan'; accepted: inprocess, packed"):
        formed.run(6, 4, 2000.0, mode="lan")
    for argv, says in ((["--pack", "3"], "--pack: 3; accepted: an integer >= 1 with --mode packed"),
                       (["--mode", "packed", "--pack", "0"], "--pack: 0; accepted"),
                       (["--mode", "lan"], "invalid choice: 'lan'")):
        with pytest.raises(SystemExit):
            formed.main(["6", "4", *argv])
        assert says in capsys.readouterr().err


def test_formed_bench_record_carries_the_machine(tmp_path):
    import json

    from bench import formed

    path = tmp_path / "formed.json"
    assert formed.main(["6", "4", "--max-time", "5", "--json", str(path)]) == 1
    rec = json.loads(path.read_text())
    assert rec["scenario"] == "formed-6+4" and rec["formed"] is False and rec["steps"] == 50
    assert rec["environment"]["cores"] >= 1 and rec["environment"]["python"]


def test_formed_bench_goes_on_from_its_checkpoint(tmp_path):
    """``--out DIR --checkpoint-every S``: a formed-shape run stopped early goes on from its
    last checkpoint when run again, and forms at the step the run straight through does."""
    import io

    from bench import formed

    n = [0]

    def stop():
        n[0] += 1
        return n[0] > 150  # past the checkpoint at step 100

    out = str(tmp_path / "f")
    first = formed.run(6, 4, 2000.0, every=1e9, out=io.StringIO(), stop=stop, out_dir=out,
                       checkpoint_every=10.0)
    assert not first["formed"] and first["steps"] == 150
    log = io.StringIO()
    again = formed.run(6, 4, 2000.0, every=1e9, out=log, out_dir=out, checkpoint_every=10.0)
    assert "resuming" in log.getvalue() and again["formed"] and again["resumed"] == 1
    straight = formed.run(6, 4, 2000.0, every=1e9, out=io.StringIO(),
                          out_dir=str(tmp_path / "s"), checkpoint_every=10.0)
    assert again["steps"] == straight["steps"] and straight["resumed"] == 0
    assert again["cpu_seconds"] > 0 and again["cpu_ms_per_robot_step"] > 0
    # once formed, the same command reports the figures instead of forming the shape again
    log = io.StringIO()
    third = formed.run(6, 4, 2000.0, every=1e9, out=log, out_dir=out, checkpoint_every=10.0)
    assert "formed before" in log.getvalue() and third == again
    other = formed.run(6, 3, 2000.0, every=1e9, out=io.StringIO(), stop=lambda: True,
                       out_dir=out, checkpoint_every=10.0)
    assert other["steps"] == 0  # another swarm's run: not this run's figures
