"""Two machines made of Linux network namespaces joined by a veth pair: the robots (and their
fake hardware, on a local router of their own) in one, the base station's router and the
bridge world in the other, on link-local addresses this test assigns. The mission completes,
and cutting the link for 5 s does not lose the run: the robots notice (lease 3 s, the LAN
configs of deploy/zenoh/), stop their wheels, reconnect and go on.

Skipped, saying why, where network namespaces cannot be made (not root, no `ip`, a kernel or
container that forbids it).
"""
import os
import re
import shutil
import subprocess
import time

import pytest

from robot_procs import REPO, SQUARE6_QUICK, Procs, free_port, summary, wait_for

pytestmark = pytest.mark.integration
BASE_IP, ROBOTS_IP = "169.254.116.1", "169.254.116.2"  # link-local, only inside our namespaces
CUT = 5.0  # s


def _ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


@pytest.fixture
def netns():
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) to make network namespaces")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (CAP_NET_ADMIN)")
    tag = f"{os.getpid() % 100000}"
    base, robots = f"ssb{tag}", f"ssr{tag}"
    vb, vr = f"ssvb{tag}", f"ssvr{tag}"
    made = []
    try:
        for ns in (base, robots):
            r = _ip("netns", "add", ns, check=False)
            if r.returncode != 0:
                pytest.skip(f"cannot create a network namespace here: {r.stderr.strip()}")
            made.append(ns)
        r = _ip("link", "add", vb, "type", "veth", "peer", "name", vr, check=False)
        if r.returncode != 0:
            pytest.skip(f"cannot create a veth pair here: {r.stderr.strip()}")
        _ip("link", "set", vb, "netns", base)
        _ip("link", "set", vr, "netns", robots)
        for ns, dev, addr in ((base, vb, BASE_IP), (robots, vr, ROBOTS_IP)):
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield {"base": base, "robots": robots, "robots_dev": vr}
    finally:
        for ns in made:
            _ip("netns", "del", ns, check=False)  # takes its end of the veth pair with it


def _in(ns):
    return ["ip", "netns", "exec", ns]


def test_robots_and_base_station_on_two_namespaces_survive_a_5_s_link_cut(netns, tmp_path):
    procs = Procs(str(tmp_path / "logs"))
    port, local_port = free_port(), free_port()
    router = f"tcp/{BASE_IP}:{port}"
    local = f"tcp/127.0.0.1:{local_port}"  # the robots' own stack router (their namespace)
    out = str(tmp_path / "run")
    zdir = os.path.join(REPO, "deploy", "zenoh")
    conf = tmp_path / "robot.toml"
    conf.write_text(f'zenoh_config = "{zdir}/lan-robot.json5"\ndriver_connect = "{local}"\n'
                    'router_grace = 60.0\n')
    try:
        procs.smartswarm("router", "router", "--config", f"{zdir}/lan-router.json5",
                         "--listen", router, prefix=_in(netns["base"]))
        procs.wait_log("router", "listening", 60)
        procs.smartswarm("world", "world", "--bridge", "--mission", SQUARE6_QUICK, "--router",
                         router, "--zenoh-config", f"{zdir}/lan-robot.json5", "--out", out,
                         "--lost-after", "30", prefix=_in(netns["base"]))
        procs.smartswarm("fake", "fake-robot", "--mission", SQUARE6_QUICK, "--listen", local,
                         prefix=_in(netns["robots"]))
        procs.wait_log("fake", "listening on", 60)
        for i in range(6):
            procs.smartswarm(f"robot{i}", "robot", "--id", str(i), "--mission", SQUARE6_QUICK,
                             "--router", router, "--config", str(conf),
                             prefix=_in(netns["robots"]))
        # Into the run (every robot stepping for 20 s), then the cut.
        wait_for(lambda: all(re.search(r"t=\s+2\d\.\d s", procs.log(f"robot{i}"))
                             for i in range(6)), 300, "every robot 20 s into the run", every=0.5)
        _ip("-n", netns["robots"], "link", "set", netns["robots_dev"], "down")
        down = time.monotonic()
        wait_for(lambda: all("router gone, wheels stopped" in procs.log(f"robot{i}")
                             for i in range(6)), 60, "every robot to notice the cut")
        time.sleep(max(0.0, CUT - (time.monotonic() - down)))  # the cut lasts 5 s at least
        _ip("-n", netns["robots"], "link", "set", netns["robots_dev"], "up")
        assert time.monotonic() - down >= CUT
        wait_for(lambda: all("router back after" in procs.log(f"robot{i}") for i in range(6)),
                 120, "every robot to reconnect")
        assert procs.wait_exit("world", 600) == 0, procs.tails()
        s = summary(out)
        assert s["completed"] and s["reason"] == "done" and s["lost"] == [], s
        assert all(s["states"][k] > 0 for k in ("task_allocation", "shaping_setup", "shaping",
                                                "movement")), s["states"]
        for i in range(6):
            assert procs.wait_exit(f"robot{i}", 60) == 0
            log = procs.log(f"robot{i}")
            assert "exit (run ended: done), wheels stopped" in log
            paused = [int(m) for m in re.findall(r"paused=(\d+)", log)]
            assert paused and paused[-1] >= 10, paused[-3:]  # held (wheels stopped) >= 1 s
    finally:
        procs.close()
