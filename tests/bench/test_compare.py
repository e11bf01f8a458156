"""`smartswarm bench --compare`: figures side by side only for the same machine and versions."""
import json

from bench.compare import lines
from deploy.cli import main
from world.environment import BENCH_KEYS, DIGEST_KEYS, differences, environment


def test_environment_carries_the_machine():
    env = environment()
    assert env["cores"] >= 1 and env["memory_gib"] > 0 and env["kernel"]
    assert set(DIGEST_KEYS) < set(BENCH_KEYS) <= set(env)
    assert differences(env, dict(env)) == []
    assert differences(env, {**env, "cores": 64}) == [f"cores: {env['cores']} vs 64"]
    assert differences(env, {k: v for k, v in env.items() if k != "zenoh"}) == [
        f"zenoh: {env['zenoh']} vs (not recorded)"]


def test_compare_gives_ratios_only_where_the_machine_matches(tmp_path, capsys):
    env = environment()
    old = [{"scenario": "a", "steps_per_second": 10.0, "environment": env, "commit": "x"},
           {"scenario": "b", "steps_per_second": 10.0, "environment": env},
           {"scenario": "c", "steps_per_second": 10.0, "cores": 2},
           {"scenario": "realtime-capacity", "capacity": 100, "environment": env}]
    new = [{"scenario": "a", "steps_per_second": 15.0, "environment": env, "commit": "y"},
           {"scenario": "b", "steps_per_second": 30.0, "environment": {**env, "cores": 8}},
           {"scenario": "c", "steps_per_second": 10.0, "environment": env},
           {"scenario": "realtime-capacity", "capacity": 120, "environment": env},
           {"scenario": "d", "steps_per_second": 1.0, "environment": env}]
    got = lines(old, new)
    assert got[0] == "a: steps/s 10 -> 15 (x 1.50; commits x -> y)"
    assert got[1].startswith("b: not comparable (cores: ") and "vs 8" in got[1]
    assert got[2] == "c: not comparable (no environment recorded in OLD)"
    assert got[3].startswith("realtime-capacity: robots at 10 Hz 100 -> 120 (x 1.20")
    assert len(got) == 4  # d is only in one file
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(old))
    b.write_text(json.dumps(new))
    assert main(["bench", "--compare", str(a), str(b)]) == 0
    assert capsys.readouterr().out.splitlines() == got
    b.write_text("{")
    assert main(["bench", "--compare", str(a), str(b)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--compare" in err[0] and "b.json" in err[0]
