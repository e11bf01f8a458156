"""The lockstep wire codec: round trips and validation of malformed messages."""
import msgpack
import numpy as np
import pytest

from runtime import wire


def tick(n=3):
    return wire.TickBatch(
        t=5, time=0.5, ids=np.arange(n, dtype=np.int32),
        pose=np.array([[1, 2, 0.5]] + [[np.nan] * 3] * (n - 1), dtype=np.float32),
        nbr=[(np.array([1], np.int32), np.array([0.7], np.float32), np.array([-1.0], np.float32))] * n,
        inbox=[[b"a", b"bc"]] * n, dead=[9], stop=False,
    )


def act(n=2):
    return wire.ActBatch(t=5, host="h0", ids=np.arange(n, dtype=np.int32),
                         cmd=np.full((n, 2), 0.1, np.float32), pkt=[b"x", None],
                         status=[{"state": "shaping"}, None], events=[[0, "log", {"a": 1}]],
                         done=[[1, "done"]], errors=[])


def test_tick_round_trip():
    b = wire.decode_tick(wire.encode_tick(tick()))
    assert b.t == 5 and b.time == 0.5 and b.ids.tolist() == [0, 1, 2]
    assert b.pose[0].tolist() == [1.0, 2.0, 0.5] and np.isnan(b.pose[1:]).all()
    assert b.nbr[2][1].dtype == np.float32 and b.nbr[2][1].tolist() == [np.float32(0.7)]
    assert b.inbox[1] == [b"a", b"bc"] and b.dead == [9] and b.stop is False


def test_tick_carries_each_packet_once_with_per_robot_indices():
    b = wire.TickBatch(t=1, time=0.1, ids=np.arange(3, dtype=np.int32),
                       pose=np.full((3, 3), np.nan, np.float32),
                       nbr=[(np.array([1, 2], np.int32), np.ones(2, np.float32), np.zeros(2, np.float32)),
                            (np.array([0], np.int32), np.ones(1, np.float32), np.zeros(1, np.float32)),
                            (np.zeros(0, np.int32), np.zeros(0, np.float32), np.zeros(0, np.float32))],
                       inbox=[[b"p1", b"p2"], [b"p0", b"p2"], []])
    msg = msgpack.unpackb(wire.encode_tick(b))
    assert sorted(msg["pkts"]) == [b"p0", b"p1", b"p2"]  # each once, not once per receiver
    t = wire.decode_tick(wire.encode_tick(b))
    assert t.inbox == [[b"p1", b"p2"], [b"p0", b"p2"], []]
    assert [n[0].tolist() for n in t.nbr] == [[1, 2], [0], []]
    assert t.nbr_off.tolist() == [0, 2, 3, 3] and t.inbox_off.tolist() == [0, 2, 4, 4]


def test_act_round_trip():
    a = wire.decode_act(wire.encode_act(act()))
    assert a.host == "h0" and a.cmd.shape == (2, 2) and a.pkt == [b"x", None]
    assert a.status[0] == {"state": "shaping"} and a.done == [[1, "done"]]


MALFORMED_TICKS = [
    (lambda m: m.update(v=2), r"tick\.v"),
    (lambda m: m.update(pose=b"\x00" * 5), r"tick\.pose"),
    (lambda m: m.update(nbr_off=b"\x00" * 4), r"tick\.nbr_off"),
    (lambda m: m.update(nbr_off=np.array([0, 2, 1, 3], np.int32).tobytes()), r"tick\.nbr_off"),
    (lambda m: m.update(nbr_dist=b"\x00" * 4), r"tick\.nbr_dist"),
    (lambda m: m.update(nbr_ids=b"\x00" * 5), r"tick\.nbr_ids"),
    (lambda m: m.update(pkts=[1]), r"tick\.pkts"),
    (lambda m: m.update(inbox=np.array([0, 1, 2, 0, 1, 0], np.int32).tobytes()), r"tick\.inbox"),
    (lambda m: m.update(inbox_off=np.array([0, 2, 4, 7], np.int32).tobytes()), r"tick\.inbox_off"),
    (lambda m: m.update(stop="yes"), r"tick\.stop"),
    (lambda m: m.pop("t"), r"tick\.t"),
    (lambda m: m.update(time=1), r"tick\.time"),
    (lambda m: m.update(dead=["x"]), r"tick\.dead"),
    (lambda m: m.update(inbox=np.array([0, 1, 0, 1, 0, 5], np.int32).tobytes()), r"tick\.inbox"),
]


@pytest.mark.parametrize("mutate,match", MALFORMED_TICKS)
def test_malformed_tick_is_rejected_with_the_field(mutate, match):
    msg = msgpack.unpackb(wire.encode_tick(tick()))
    mutate(msg)
    with pytest.raises(wire.WireError, match=match):
        wire.decode_tick(msgpack.packb(msg, use_bin_type=True))


@pytest.mark.parametrize("data", [b"", b"\xc1", msgpack.packb([1, 2])])
def test_garbage_is_rejected(data):
    with pytest.raises(wire.WireError):
        wire.decode_act(data)


def test_malformed_act_fields():
    msg = msgpack.unpackb(wire.encode_act(act()))
    msg["cmd"] = b"\x00" * 12
    with pytest.raises(wire.WireError, match=r"act\.cmd"):
        wire.decode_act(msgpack.packb(msg, use_bin_type=True))


@pytest.mark.parametrize("mutate,match", MALFORMED_TICKS[1:])  # [0]: the version, checked first
def test_fast_tick_path_accepts_no_malformed_tick(mutate, match):
    """The fast path of decode_tick leaves every bad tick to the field-by-field check."""
    msg = msgpack.unpackb(wire.encode_tick(tick()))
    assert wire._fast_tick(msg) is not None  # a good one takes the fast path
    mutate(msg)
    assert wire._fast_tick(msg) is None


def test_fast_and_checked_tick_decode_the_same():
    msg = msgpack.unpackb(wire.encode_tick(tick()))
    a, b = wire._fast_tick(msg), wire._checked_tick(msg)
    for f in ("ids", "pose", "nbr_off", "nbr_ids", "nbr_dist", "nbr_azi", "inbox_off", "inbox_idx"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()
    assert (a.t, a.time, a.packets, a.dead, a.stop) == (b.t, b.time, b.packets, b.dead, b.stop)
