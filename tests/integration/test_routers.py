"""A swarm split over two linked zenoh routers: the same lockstep trajectory as over one.

Router A runs in this process, router B is a ``smartswarm router --connect A`` process; the
world and half the hosts talk to A, the other half to B, so every tick and act of B's hosts
crosses the link between the routers.
"""
import json
import subprocess
import sys

import pytest

from deploy.supervisor import run
from runtime.platform.transport import Transport, free_port

from integration_helpers import probe_config, processes_mentioning, wait_for

pytestmark = pytest.mark.integration


def _clients_per_router(tx: Transport) -> dict[str, int]:
    """Client sessions of every router reachable from ``tx`` (its admin space)."""
    out = {}
    for key, payload in tx.get("@/*/router", timeout=2.0):
        sessions = json.loads(payload).get("sessions", [])
        out[key] = sum(1 for s in sessions if s.get("whatami") == "client")
    return out


def test_two_linked_routers_give_the_one_router_trajectory(tmp_path):
    cfg = probe_config(n=6, max_time=3.0)
    one = run(cfg, str(tmp_path / "one"))
    assert one["completed"] and one["steps"] == 30

    a, b = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
    with Transport.router(a) as router_a:
        proc = subprocess.Popen([sys.executable, "-m", "deploy", "router", "--listen", b,
                                 "--connect", a], stdout=subprocess.PIPE, text=True)
        try:
            assert "linked to" in proc.stdout.readline()
            wait_for(lambda: len(_clients_per_router(router_a)) == 2, 30, "router B to link to A")
            seen: list[dict[str, int]] = []

            def progress(info: dict) -> None:
                if not seen:  # once, while every host is connected
                    seen.append(_clients_per_router(router_a))

            two = run(cfg, str(tmp_path / "two"), router=a, host_routers=[a, b], progress=progress)
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    hosts = json.loads((tmp_path / "two" / "config.json").read_text())["hosts"]
    assert [h["connect"] for h in hosts] == [a] * 3 + [b] * 3
    # B carried its three hosts; A the world, the supervisor and the other three.
    assert sorted(seen[0].values()) == [3, 5]
    assert two["completed"] and two["steps"] == 30
    assert two["trajectory_sha256"] == one["trajectory_sha256"]

    embedded = run(cfg, str(tmp_path / "embedded"), routers=2)  # both routers in the supervisor
    assert embedded["trajectory_sha256"] == one["trajectory_sha256"]
    assert processes_mentioning(str(tmp_path)) == []


def test_free_ports_stay_out_of_the_range_outgoing_connections_take():
    """An embedded router's port comes from below the kernel's ephemeral range, so a client's
    outgoing connection cannot take it between the choice and the router's bind; and it is
    free: a router listens on it."""
    from runtime.platform.transport import _ephemeral_low

    low = _ephemeral_low()
    ports = [free_port() for _ in range(50)]
    assert all(10000 <= p < low for p in ports), ports
    endpoint = f"tcp/127.0.0.1:{ports[0]}"
    with Transport.router(endpoint) as router:
        assert router is not None
