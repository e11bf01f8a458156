"""The lockstep wire codec (the world's state, the hosts' acts): round trips and validation
of malformed messages."""
import msgpack
import numpy as np
import pytest

from runtime.platform import wire


def state(n=3):
    return wire.StateBatch(
        t=5, time=0.5, ids=np.arange(n, dtype=np.int32) * 2,
        xy=np.arange(2 * n, dtype=np.float64).reshape(n, 2) / 3, theta=np.linspace(-1, 1, n),
        send=np.array([0, 2], np.int32), packets=[b"a", b"bc"], dead=[9], stop=False,
    )


def act(n=2):
    return wire.ActBatch(t=5, host="h0", ids=np.arange(n, dtype=np.int32),
                         cmd=np.full((n, 2), 0.1, np.float32), pkt=[b"x", None],
                         status=[{"state": "shaping"}, None], events=[[0, "log", {"a": 1}]],
                         done=[[1, "done"]], errors=[])


def test_state_round_trip_is_exact():
    s = state()
    b = wire.decode_state(wire.encode_state(s))
    assert b.t == 5 and b.time == 0.5 and b.ids.tolist() == [0, 2, 4]
    assert b.xy.dtype == np.float64 and b.xy.tobytes() == s.xy.tobytes()  # float64: no rounding
    assert b.theta.tobytes() == s.theta.tobytes() and b.send.tolist() == [0, 2]
    assert b.packets == [b"a", b"bc"] and b.dead == [9] and b.stop is False


def test_act_round_trip():
    a = wire.decode_act(wire.encode_act(act()))
    assert a.host == "h0" and a.cmd.shape == (2, 2) and a.pkt == [b"x", None]
    assert a.status[0] == {"state": "shaping"} and a.done == [[1, "done"]]


MALFORMED_TICKS = [
    (lambda m: m.update(v=2), r"tick\.v"),
    (lambda m: m.update(xy=b"\x00" * 5), r"tick\.xy"),
    (lambda m: m.update(theta=b"\x00" * 8), r"tick\.theta"),
    (lambda m: m.update(ids=np.array([0, 4, 2], np.int32).tobytes()), r"tick\.ids"),
    (lambda m: m.update(ids=b"\x00" * 5), r"tick\.ids"),
    (lambda m: m.update(send=np.array([2, 0], np.int32).tobytes()), r"tick\.send"),
    (lambda m: m.update(send=np.array([0, 3], np.int32).tobytes()), r"tick\.send"),
    (lambda m: m.update(send=b"\x00" * 3), r"tick\.send"),
    (lambda m: m.update(pkts=[b"a"]), r"tick\.pkts"),
    (lambda m: m.update(pkts=[b"a", 1]), r"tick\.pkts"),
    (lambda m: m.update(stop="yes"), r"tick\.stop"),
    (lambda m: m.pop("t"), r"tick\.t"),
    (lambda m: m.update(time=1), r"tick\.time"),
    (lambda m: m.update(dead=["x"]), r"tick\.dead"),
    (lambda m: m.update(time=float("nan")), r"tick\.time"),
    (lambda m: m.update(xy=np.array([[0, 0], [np.inf, 0], [0, 0]], np.float64).tobytes()),
     r"tick\.xy"),
    (lambda m: m.update(xy=np.full((3, 2), 1e300).tobytes()), r"tick\.xy"),
    (lambda m: m.update(theta=np.array([0, np.nan, 0], np.float64).tobytes()), r"tick\.theta"),
]


@pytest.mark.parametrize("mutate,match", MALFORMED_TICKS)
def test_malformed_tick_is_rejected_with_the_field(mutate, match):
    msg = msgpack.unpackb(wire.encode_state(state()))
    mutate(msg)
    with pytest.raises(wire.WireError, match=match):
        wire.decode_state(msgpack.packb(msg, use_bin_type=True))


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
def test_fast_state_path_accepts_no_malformed_tick(mutate, match):
    """The fast path of decode_state leaves every bad state to the field-by-field check."""
    msg = msgpack.unpackb(wire.encode_state(state()))
    assert wire._fast_state(msg) is not None  # a good one takes the fast path
    mutate(msg)
    assert wire._fast_state(msg) is None


def test_fast_and_checked_state_decode_the_same():
    msg = msgpack.unpackb(wire.encode_state(state()))
    a, b = wire._fast_state(msg), wire._checked_state(msg)
    for f in ("ids", "xy", "theta", "send"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
    assert (a.t, a.time, a.packets, a.dead, a.stop) == (b.t, b.time, b.packets, b.dead, b.stop)
