"""Fuzz: random and mutated tick, act, control and progress payloads fed to the decoders of
the world, a host and the supervisor (each behind the run's secret, as on the wire).

Every input must be either used or dropped and counted; nothing may raise. Inputs: random
bytes, random msgpack values, valid messages with fields replaced by random values, and valid
messages with bytes flipped; each both sealed with the run's secret (to reach the decoders
behind it) and not (to be dropped as unauthenticated). A fixed budget of examples each.
"""
import copy
import threading

import msgpack
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deploy.cmd_run import progress_line
from deploy.supervisor import _progress
from runtime.platform import auth, wire
from runtime.platform.host import _Lost, _Ticks
from runtime.platform.hostcore import HostCore
from world.config import resolve
from world.core import WorldCore
from world.world import WorldProcess

AGG = "agents.examples.aggregate:Aggregate"
KEY = bytes(range(32))
SEALER = auth.Sealer(KEY)
FUZZ = settings(max_examples=100, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

CFG = resolve({"seed": 1, "max_time": 5.0, "robots": [
    {"id": i, "role": "worker", "script": AGG, "x": float(i), "y": 0.0} for i in range(4)]},
    pack=2)

leaf = st.one_of(st.none(), st.booleans(), st.integers(-2**40, 2**40),
                 st.floats(allow_nan=True), st.text(max_size=8), st.binary(max_size=24))
value = st.recursive(leaf, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.one_of(st.text(max_size=4),
                                                           st.integers(-2**40, 2**40),
                                                           st.binary(max_size=3)),
                                                 inner, max_size=4)), max_leaves=12)


def _valid_state(t: int = 0) -> dict:
    core = WorldCore(CFG)
    core.t = t
    core._packets = [b"p0", None, b"p2", None]
    return msgpack.unpackb(wire.encode_state(core.state()), raw=False)


def _valid_act(host: str = "h0", t: int = 0) -> dict:
    ids = [0, 2] if host == "h0" else [1, 3]
    a = wire.ActBatch(t, host, np.array(ids, np.int32), np.zeros((2, 2), np.float32),
                      [b"x", None], [{"state": "s"}, None], [[ids[0], "log", {"a": 1}]],
                      [[ids[1], "done"]], [])
    return msgpack.unpackb(wire.encode_act(a), raw=False)


_VALID = {
    "tick": _valid_state(),
    "act": _valid_act(),
    "control": {"v": 1, "cmd": "stop", "reason": "why"},
    "progress": {"v": 1, "t": 3, "time": 0.3, "robots": 4, "rsps": 1.0, "states": {}},
}
VALID = {k: (lambda v=v: copy.deepcopy(v)) for k, v in _VALID.items()}


def payloads(kind: str):
    """Strategy of raw payloads (bytes on the wire) for messages of ``kind``."""
    def replaced(d, k, v):
        d = dict(d)
        d[k] = v
        return d

    fields = st.builds(lambda k, v: replaced(VALID[kind](), k, v),
                       st.sampled_from(sorted(VALID[kind]())), value)
    extra = st.builds(lambda k, v: {**VALID[kind](), k: v}, st.text(max_size=6), value)
    body = st.one_of(
        st.binary(max_size=200),
        value.map(lambda v: msgpack.packb(v, use_bin_type=True)),
        fields.map(lambda d: msgpack.packb(d, use_bin_type=True)),
        extra.map(lambda d: msgpack.packb(d, use_bin_type=True)),
        st.builds(_flip, st.just(kind), st.integers(0, 10**6), st.integers(1, 255)),
    )
    return st.tuples(body, st.booleans()).map(
        lambda bs: SEALER.seal(kind, bs[0]) if bs[1] else bs[0])


def _flip(kind: str, pos: int, xor: int) -> bytes:
    b = bytearray(msgpack.packb(VALID[kind](), use_bin_type=True))
    b[pos % len(b)] ^= xor
    return bytes(b)


class _Queue:
    """A subscription's ``recv(timeout=0)`` over a list (the world's control input)."""

    def __init__(self, items):
        self.items = list(items)

    def recv(self, timeout=None):
        return self.items.pop(0) if self.items else None


def _world() -> WorldProcess:
    w = WorldProcess.__new__(WorldProcess)  # the decoders only; no transport
    w.core = WorldCore(CFG)
    w.sealer, w.rejects, w.host_rejects = SEALER, auth.Rejects("world"), {}
    w.stopping, w.stop_reason = threading.Event(), "interrupted"
    w.hosts_alive = _Queue([])
    w.up = set()
    return w


@FUZZ
@given(st.lists(payloads("act"), min_size=1, max_size=4))
def test_world_act_decoder(datas):
    w = _world()
    got = {}
    for data in datas:
        act = w.accept(data)
        if act is None:
            continue
        assert act.host in w.core.hosts
        if act.t == w.core.t:
            got.setdefault(act.host, act)
    w.core.apply(got)  # what an accepted act does to the world must not raise either
    assert w.rejects.total() + len([d for d in datas if w.accept(d) is not None]) >= len(datas)


@FUZZ
@given(st.lists(payloads("control"), min_size=1, max_size=4))
def test_world_control_decoder(datas):
    w = _world()
    w.control = _Queue([("smartswarm/r/control", d) for d in datas])
    w._events()
    assert w.stopping.is_set() or w.rejects.total("control") == len(datas)
    assert isinstance(w.stop_reason, str)


@FUZZ
@given(st.lists(payloads("tick"), min_size=1, max_size=4))
def test_host_tick_decoder(datas):
    robots = [r for r in CFG["robots"] if r["id"] in (0, 2)]
    core = HostCore("h0", robots, seed=1)
    core.start()
    inbox = _Ticks(core, SEALER)
    try:
        for data in datas:
            try:
                tick = inbox.decode(data)
            except _Lost:
                continue  # the host exits: a clean ending, not a crash
            if tick is not None and not tick.stop:
                inbox.answer(core.step(tick))
    finally:
        core.stop()


@FUZZ
@given(payloads("progress"))
def test_supervisor_progress_decoder(data):
    rejects = auth.Rejects("supervisor")
    info = _progress(SEALER, rejects, data)
    if info is None:
        assert rejects.total("progress") == 1
    else:
        assert isinstance(progress_line(info), str)


def test_the_strategies_reach_past_the_seal():
    """The fuzz is not only the MAC check: valid sealed messages are accepted."""
    w = _world()
    assert w.accept(SEALER.seal("act", msgpack.packb(_valid_act(), use_bin_type=True)))
    assert not w.rejects.counts
    core = HostCore("h0", [r for r in CFG["robots"] if r["id"] in (0, 2)], seed=1)
    assert _Ticks(core, SEALER).decode(SEALER.seal("tick", wire.encode_state(
        WorldCore(CFG).state()))) is not None
    assert _progress(SEALER, auth.Rejects("s"), SEALER.seal("progress", wire.pack(
        {"t": 1, "time": 0.1, "robots": 4, "rsps": 2.0, "states": {}}))) is not None
