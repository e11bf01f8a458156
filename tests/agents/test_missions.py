"""Mission files: validation errors, overrides, and a seeded smoke test of every shipped one."""
import pytest

from agents.missions import MissionError, load_mission, mission_names


def _write(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_text(text)
    return str(p)


BASE = 'workers = 10\nguides = 4\n[[stage]]\nshape = "clover"\ntargets = [[1.0, 0.0]]\n'


@pytest.mark.parametrize("text,field", [
    ("wokers = 3\n" + BASE, "mission.wokers"),
    (BASE.replace("workers = 10", "workers = 0"), "mission.workers"),
    (BASE.replace("workers = 10", 'workers = "ten"'), "mission.workers"),
    ('robot = "tank"\n' + BASE, "mission.robot"),
    ('centroid = "guess"\n' + BASE, "mission.centroid"),
    ("loss = 1.5\n" + BASE, "mission.loss"),
    (BASE + "[cp]\ndensity = -1\n", "mission.cp.density"),
    (BASE + "[cp]\ndensty = 0.7\n", "mission.cp.densty"),
    (BASE + '[worker]\nshape_table = "open"\n', "mission.worker.shape_table"),
    ("workers = 10\n", "mission.stage"),
    (BASE.replace('"clover"', '"star"'), "mission.stage[0].shape"),
    (BASE.replace("targets = [[1.0, 0.0]]", "targets = [[1.0]]"), "mission.stage[0].targets"),
    (BASE.replace("targets = [[1.0, 0.0]]", ""), "mission.stage[0].targets"),
    (BASE.replace('"clover"', '"custom"'), "mission.stage[0].points"),
    (BASE + "colour = 3\n", "mission.stage[0].colour"),
    ("workers = [\n", "not valid TOML"),
])
def test_bad_fields_name_the_field(tmp_path, text, field):
    with pytest.raises(MissionError) as e:
        load_mission(_write(tmp_path, text))
    msg = str(e.value)
    assert field in msg and "\n" not in msg


def test_unknown_name_lists_the_shipped_missions():
    with pytest.raises(MissionError, match="clover-50"):
        load_mission("no-such-mission")
    with pytest.raises(MissionError, match="accepted"):
        load_mission(None, colour="red")


def test_overrides_apply_and_are_validated():
    m = load_mission("clover-50", shape="circle", workers=30, guides=5, robot="holonomic",
                     loss=0.1, max_time=99.0, seed=4)
    d = m.data
    assert (d["workers"], d["guides"], d["robot"], d["loss"], d["max_time"], d["seed"]) == \
        (30, 5, "holonomic", 0.1, 99.0, 4)
    assert d["stage"][0]["shape"] == "circle" and len(d["stage"][0]["shape_targets"]) == 5
    with pytest.raises(MissionError, match="mission.robot"):
        load_mission("clover-50", robot="tank")


def test_run_config_layout():
    rc = load_mission("clover-50").run_config(7)
    robots = rc["robots"]
    assert [r["id"] for r in robots] == list(range(54))
    assert {r["role"] for r in robots[:50]} == {"worker"} and {r["role"] for r in robots[50:]} == {"guide"}
    assert all(r["script"] == "agents.worker:Worker" and not r["localization"] for r in robots[:50])
    assert all(r["script"] == "agents.guide:Guide" and r["localization"] for r in robots[50:])
    assert robots[50]["params"]["guide_ids"] == list(range(50, 54))
    assert rc["finish_roles"] == ["guide"] and rc["world"]["model"] == "khepera"
    assert rc["world"]["range"] == 4.0 and rc["max_time"] > 0 and rc["mission"]["workers"] == 50
    # guides start in their own square at (c, c), c = floor(h + 4) = 5 for 50 workers
    gx = [r["x"] for r in robots[50:]]
    assert all(4.0 < x < 6.0 for x in gx)


@pytest.mark.parametrize("name", mission_names())
def test_every_shipped_mission_builds_a_deterministic_run_config(name):
    m = load_mission(name)
    a, b = m.run_config(3), m.run_config(3)
    assert a == b
    assert a["robots"] != m.run_config(4)["robots"]
    n, g = m.data["workers"], m.data["guides"]
    assert len(a["robots"]) == n + g
    for st in m.data["stage"]:
        assert len(st["shape_targets"]) >= 1 and st["targets"]
    # run configs must be msgpack-able (they travel to the hosts)
    import msgpack
    msgpack.packb(a)
