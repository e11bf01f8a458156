"""Routers per host group: the CLI flags, the run config field and the dealing of hosts."""
import pytest

from deploy.cli import main
from world.config import ConfigError, resolve, split_hosts


@pytest.mark.parametrize("argv,field", [
    (["--routers", "0"], "--routers"),
    (["--routers", "two"], "--routers"),
    (["--routers", "17"], "--routers"),
    (["--routers", "2", "--router", "tcp/127.0.0.1:7447"], "--routers"),
    (["--routers", "2", "--inprocess"], "--routers"),
    (["--router", "tcp/127.0.0.1:7447", "--router", "tcp/127.0.0.1:7447"], "--router"),
    (["--router", "tcp/127.0.0.1:7447", "--router", "tcp/127.0.0.1"], "--router"),
    (["router", "--connect", "tcp/nowhere"], "--connect"),
])
def test_bad_router_flags_are_one_line_errors(argv, field, capsys, tmp_path):
    out = tmp_path / "out"
    cmd = argv if argv[0] == "router" else ["run", *argv, "--out", str(out)]
    assert main(cmd) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "accepted" in err[0], err
    assert not out.exists()


def _robots(n):
    return [{"id": i, "script": "agents.examples.aggregate:Aggregate", "x": float(i), "y": 0.0}
            for i in range(n)]


def test_split_hosts_deals_contiguous_nearly_equal_groups():
    hosts = [{"name": f"h{i}", "robots": [i]} for i in range(5)]
    got = [h["connect"] for h in split_hosts(hosts, ["tcp/a:1", "tcp/b:2"])]
    assert got == ["tcp/a:1"] * 3 + ["tcp/b:2"] * 2
    got = [h["connect"] for h in split_hosts(hosts[:2], ["tcp/a:1", "tcp/b:2", "tcp/c:3"])]
    assert got == ["tcp/a:1", "tcp/b:2"]  # more routers than hosts: the last has none
    assert "connect" not in hosts[0]  # the caller's entries are left alone
    with pytest.raises(ConfigError, match=r"routers\[1\]"):
        split_hosts(hosts, ["tcp/a:1", "b"])


@pytest.mark.parametrize("bad", [7, "", "nowhere", "tcp/a b:1", None])
def test_a_host_connect_field_is_checked(bad):
    cfg = {"robots": _robots(2), "hosts": [{"name": "h0", "robots": [0]},
                                           {"name": "h1", "robots": [1], "connect": bad}]}
    with pytest.raises(ConfigError, match=r"^hosts\[1\]\.connect: .*accepted: a zenoh endpoint"):
        resolve(cfg)


def test_a_host_connect_field_is_kept():
    cfg = {"robots": _robots(2), "hosts": [{"name": "h0", "robots": [0]},
                                           {"name": "h1", "robots": [1], "connect": "tcp/b:7448"}]}
    assert [h.get("connect") for h in resolve(cfg)["hosts"]] == [None, "tcp/b:7448"]
