"""The deployment medium (runtime/platform/rab.py): range and bearing from the senders' own poses."""
import math

import msgpack
import numpy as np
import pytest

from runtime.platform.rab import BeaconError, RabMedium, decode_beacon, encode_beacon, range_bearing


def test_range_bearing_by_hand():
    # Receiver at the origin facing +x: a robot at (3, 4) is 5 m away at atan2(4, 3).
    d, a = range_bearing((0.0, 0.0, 0.0), 3.0, 4.0)
    assert d == pytest.approx(5.0) and a == pytest.approx(math.atan2(4, 3))
    # Facing +y (theta = pi/2): a robot straight ahead along +y is at azimuth 0 ...
    d, a = range_bearing((1.0, 1.0, math.pi / 2), 1.0, 3.0)
    assert d == pytest.approx(2.0) and a == pytest.approx(0.0)
    # ... one at +x is on the right (-pi/2), one at -x on the left (+pi/2).
    assert range_bearing((1.0, 1.0, math.pi / 2), 2.0, 1.0)[1] == pytest.approx(-math.pi / 2)
    assert range_bearing((1.0, 1.0, math.pi / 2), 0.0, 1.0)[1] == pytest.approx(math.pi / 2)
    # Behind: azimuth -pi (the interval is [-pi, pi)), whichever way round the heading wraps.
    assert range_bearing((0.0, 0.0, 0.0), -1.0, 0.0)[1] == pytest.approx(-math.pi)
    # Heading 3 rad, target at (cos 2, sin 2): 1 m at 2 - 3 = -1 rad.
    d, a = range_bearing((0.0, 0.0, 3.0), math.cos(2.0), math.sin(2.0))
    assert d == pytest.approx(1.0) and a == pytest.approx(-1.0)
    # Heading -3 rad, target at angle 3 rad: 6 rad apart, i.e. 6 - 2 pi = -0.283 rad.
    _, a = range_bearing((0.0, 0.0, -3.0), math.cos(3.0), math.sin(3.0))
    assert a == pytest.approx(6.0 - 2 * math.pi)


def test_beacon_round_trip_and_malformed_fields():
    b = decode_beacon(encode_beacon(7, 42, (1.5, -2.25, 0.5), b"pkt"))
    assert (b.sender, b.step, b.packet) == (7, 42, b"pkt")
    assert b.pose == pytest.approx((1.5, -2.25, 0.5))
    assert decode_beacon(encode_beacon(3, 0, None, None)).pose is None
    bad = [b"\xc1", msgpack.packb([1]), msgpack.packb({"v": 2, "id": 1, "k": 0}),
           msgpack.packb({"v": 1, "id": "x", "k": 0}),
           msgpack.packb({"v": 1, "id": 1, "k": 0, "pose": b"123"}),
           msgpack.packb({"v": 1, "id": 1, "k": 0, "pose": np.array([np.nan, 0, 0], "<f4").tobytes()}),
           msgpack.packb({"v": 1, "id": 1, "k": 0, "pkt": 5})]
    fields = ["not msgpack", "expected a map", "beacon.v", "beacon.id", "beacon.pose",
              "beacon.pose", "beacon.pkt"]
    for data, field in zip(bad, fields):
        with pytest.raises(BeaconError, match=field):
            decode_beacon(data)


def test_neighbour_table_and_inbox_by_hand():
    m = RabMedium(1, range_m=2.0)
    m.hear(encode_beacon(5, 10, (1.0, 1.0, 0.0), b"five"), now=0.0)
    m.hear(encode_beacon(3, 10, (0.0, -0.5, 0.0), None), now=0.0)
    m.hear(encode_beacon(9, 10, (3.0, 1.0, 0.0), b"far"), now=0.0)
    m.hear(encode_beacon(1, 10, (0.0, 1.0, 0.0), b"me"), now=0.0)
    m.hear(b"garbage", now=0.0)
    v = m.deliver((0.0, 1.0, math.pi / 2), now=0.1)     # at (0, 1), facing +y
    assert v.nbr_ids.tolist() == [3, 5]                  # 9 is 3 m away: dropped
    assert v.nbr_dist.tolist() == pytest.approx([1.5, 1.0])
    # 3 is straight behind (-pi), 5 on the right (-pi/2).
    assert v.nbr_azi.tolist() == pytest.approx([-math.pi, -math.pi / 2], abs=1e-6)
    assert v.inbox == [b"five"]
    assert (m.malformed, m.out_of_range) == (1, 1)
    assert m.deliver((0.0, 1.0, 0.0), now=0.2).inbox == []  # each packet is delivered once
    # A sender not heard for longer than `stale` leaves the table; no own pose: nobody.
    assert m.deliver((0.0, 1.0, 0.0), now=0.0 + m.stale + 0.01).nbr_ids.tolist() == []
    assert m.deliver(None, now=0.1).nbr_ids.tolist() == []


def test_several_packets_of_one_sender_keep_their_order_and_the_backlog_bound():
    m = RabMedium(0, range_m=5.0)
    for k in range(12):
        m.hear(encode_beacon(2, k, (1.0, 0.0, 0.0), bytes([k])), now=0.01 * k)
    v = m.deliver((0.0, 0.0, 0.0), now=0.2)
    assert v.inbox == [bytes([k]) for k in range(4, 12)] and m.dropped == 4
    with pytest.raises(ValueError, match="range_m"):
        RabMedium(0, range_m=0)
