"""`smartswarm export DIR --mcap FILE`: read back with the mcap reader, message counts per
topic and a pose against trajectory.csv."""
from __future__ import annotations

import json
import math
import os
from collections import Counter

import pytest

from viewer_helpers import record, trajectory

pytest.importorskip("foxglove", reason="foxglove-sdk not installed (pip install '.[test]')")
reader_mod = pytest.importorskip("mcap.reader")
decoder_mod = pytest.importorskip("mcap_protobuf.decoder")


def test_export_reads_back(tmp_path):
    from deploy.cli import main

    run = record(str(tmp_path / "run"), max_time=15.0)
    out = tmp_path / "run.mcap"
    assert main(["export", run, "--mcap", str(out)]) == 0
    traj = trajectory(run)
    steps = sorted(traj)
    events = [json.loads(line) for line in open(os.path.join(run, "events.jsonl"))]
    status = Counter(e["robot"] for e in events if e["kind"] == "status")
    others = sum(1 for e in events if e["kind"] != "status")
    with open(out, "rb") as f:
        reader = reader_mod.make_reader(f, decoder_factories=[decoder_mod.DecoderFactory()])
        summary = reader.get_summary()
        counts = {c.topic: summary.statistics.channel_message_counts.get(c.id, 0)
                  for c in summary.channels.values()}
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        expected = {"/swarm/poses": len(steps), "/swarm/scene": len(steps), "/events": others}
        expected.update({f"/robot/{r}/status": k for r, k in status.items()})
        assert counts == expected
        assert schemas["/swarm/poses"] == "foxglove.PosesInFrame"
        assert schemas["/swarm/scene"] == "foxglove.SceneUpdate"
        assert schemas["/events"] == "foxglove.Log"
        # one pose: the middle frame's robot 3, against the CSV row
        ids = [int(i) for i in next(c for c in summary.channels.values()
                                    if c.topic == "/swarm/poses").metadata["ids"].split(",")]
        mid = steps[len(steps) // 2]
        t_mid, x, y = traj[mid][3]
        seen = 0
        for _schema, _channel, message, poses in reader.iter_decoded_messages(topics=["/swarm/poses"]):
            seen += 1
            if message.log_time != round(t_mid * 1e9):
                continue
            p = poses.poses[ids.index(3)]
            assert (p.position.x, p.position.y) == pytest.approx((x, y), abs=1e-9)
            yaw = 2 * math.atan2(p.orientation.z, p.orientation.w)
            row = [r for r in open(os.path.join(run, "trajectory.csv"))
                   if r.startswith(f"{mid},") and r.split(",")[2] == "3"][0]
            assert math.remainder(yaw - float(row.split(",")[5]), 2 * math.pi) == pytest.approx(0, abs=1e-9)
            break
        else:
            pytest.fail(f"no /swarm/poses message at t = {t_mid} s (saw {seen})")
        for _s, _c, message, log in reader.iter_decoded_messages(topics=["/events"]):
            assert log.name.startswith("robot ") or log.name == "world"
            break


def test_export_bad_input(tmp_path, capsys):
    from deploy.cli import main

    assert main(["export", str(tmp_path), "--mcap", str(tmp_path / "x.mcap")]) == 2
    assert "trajectory.csv" in capsys.readouterr().err
