"""The zenoh-cli msgpack decoder (deploy/zenoh_decoder.py) on a live swarm, via the real `zenoh`."""
import json
import os
import shutil
import tomllib

import msgpack
import pytest

from deploy.zenoh_decoder import decode_msgpack
from robot_procs import REPO, SQUARE6_QUICK, Procs, free_port, wait_for


def test_decoder_renders_nested_packets_and_packed_arrays():
    inner = msgpack.packb({"v": 1, "s": 3, "b": [["cp", 0.5]]})
    payload = msgpack.packb({"v": 1, "ids": b"\x01\x00\x00\x00\x02\x00\x00\x00",
                             "pose": b"\x00\x00\x80\x3f" * 3, "pkt": inner, "blob": b"\x01\x02\x03"})
    got = json.loads(decode_msgpack("k", payload))
    assert got == {"v": 1, "ids": {"bytes": 8, "i32": [1, 2]},
                   "pose": {"bytes": 12, "f32": [1.0, 1.0, 1.0]},
                   "pkt": {"v": 1, "s": 3, "b": [["cp", 0.5]]},
                   "blob": {"bytes": 3, "hex": "010203"}}
    assert json.loads(decode_msgpack("k", b"\xc1"))["not_msgpack"] == "FormatError"
    assert decode_msgpack("k", b"") == "(empty)"


def test_the_extra_registers_the_entry_point():
    with open(os.path.join(REPO, "pyproject.toml"), "rb") as f:
        meta = tomllib.load(f)["project"]
    assert meta["entry-points"]["zenoh_cli.codecs.decoders"]["msgpack"] == \
        "deploy.zenoh_decoder:decode_msgpack"
    assert any(d.startswith("zenoh-cli") for d in meta["optional-dependencies"]["tools"])


@pytest.mark.integration
@pytest.mark.skipif(shutil.which("zenoh") is None, reason="zenoh-cli not installed (pip install -e '.[tools]')")
def test_zenoh_subscribe_with_the_decoder_prints_a_live_swarm(tmp_path):
    # The entry point as an installed distribution declares it (this checkout may be on the
    # path without being installed): a dist-info directory on PYTHONPATH.
    dist = tmp_path / "shim" / "smartswarm_decoder-0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: smartswarm-decoder\nVersion: 0\n")
    (dist / "entry_points.txt").write_text(
        "[zenoh_cli.codecs.decoders]\nmsgpack = deploy.zenoh_decoder:decode_msgpack\n")
    router = f"tcp/127.0.0.1:{free_port()}"
    procs = Procs(str(tmp_path / "logs"))
    try:
        procs.smartswarm("router", "router", "--listen", router)
        procs.wait_log("router", "listening", 60)
        procs.smartswarm("robot", "robot", "--id", "4", "--mission", SQUARE6_QUICK, "--router",
                         router, "--driver", "sim", "--start", "now")
        procs.wait_log("robot", "robot 4 t=", 120)
        env_path = os.pathsep.join([str(tmp_path / "shim"), REPO])
        procs.spawn("zenoh", ["env", f"PYTHONPATH={env_path}", shutil.which("zenoh"),
                              "--mode", "client", "--connect", router, "subscribe", "-k",
                              "smartswarm/**", "--decoder", "msgpack",
                              "--line", "{key} {value}"])

        def beacons():
            return [ln for ln in procs.log("zenoh").splitlines()
                    if ln.startswith("smartswarm/square6quick/robot/4/radio ")]

        wait_for(lambda: len(beacons()) >= 5, 120, "decoded beacons from zenoh subscribe")
        procs.interrupt("zenoh")
        msg = json.loads(beacons()[-1].split(" ", 1)[1])
        assert msg["v"] == 1 and msg["id"] == 4 and msg["pose"]["bytes"] == 12
        assert len(msg["pose"]["f32"]) == 3
        acts = [ln for ln in procs.log("zenoh").splitlines()
                if ln.startswith("smartswarm/square6quick/act/robot4 ")]
        assert acts and json.loads(acts[-1].split(" ", 1)[1])["ids"]["i32"] == [4]
    finally:
        procs.close()
