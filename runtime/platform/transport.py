"""The zenoh transport: the only module of runtime/ and world/ that imports zenoh.

One :class:`Transport` is one zenoh session. ``Transport.router(listen)`` opens the embedded
router the supervisor runs on loopback; ``Transport.client(connect)`` the sessions of the world
and the hosts. Both have multicast scouting and gossip off, ``scouting/delay`` 0 and shared
memory off, so a session is usable a few milliseconds after it opens and nothing leaks onto the
LAN. A zenoh JSON5 file can replace the generated config (``config_file``) for external routers.

Every subscriber feeds a Python ``queue.Queue`` (one callback, no per-message Python objects
beyond the payload bytes), so receivers can wait with a timeout. Every resource is undeclared and
the session closed by :meth:`Transport.close` (also a context manager): a declared callback left
open would keep the interpreter from exiting.
"""
from __future__ import annotations

import json
import queue
import random
import socket
from typing import Callable

import zenoh

# zenoh's thread pools (environment variable ZENOH_RUNTIME, read once per process when the
# first session opens) for a robot host: every pool handed over to one worker thread. On
# zenoh's default pools (six workers per process) a received message crosses from an rx
# thread to an app thread before it reaches Python; bench/zenohcost.py measures both. Only
# for a process with one link and little traffic: with one worker, a thread blocked (a full
# channel, a put held back by congestion) holds up every other task of the session, so the
# world and routers keep zenoh's defaults.
HOST_RUNTIME = ("(app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), "
                "rx: (handover: app), net: (handover: app))")
RUNTIME_ENV = "ZENOH_RUNTIME"

_BASE = {
    "scouting/multicast/enabled": False,
    "scouting/gossip/enabled": False,
    "scouting/delay": 0,
    "transport/shared_memory/enabled": False,
}


def _ephemeral_low() -> int:
    """The lowest port the kernel hands out to outgoing connections."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free right now on ``host`` (for an embedded router to listen on).

    Taken below the kernel's ephemeral range when there is room: a port from that range
    (what binding port 0 gives) can be handed to another socket's outgoing connection before
    the router binds it, and the router then fails with "address already in use"."""
    low = _ephemeral_low()
    rng = random.Random()
    for _ in range(200 if low > 11000 else 0):
        port = rng.randrange(10000, low)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _config(mode: str, endpoints_key: str, endpoints: list[str], config_file: str | None,
            extra: dict | None = None, lease: float | None = None) -> zenoh.Config:
    if config_file:
        cfg = zenoh.Config.from_file(config_file)
    else:
        cfg = zenoh.Config()
        for key, value in {**_BASE, **(extra or {})}.items():
            cfg.insert_json5(key, json.dumps(value))
        cfg.insert_json5("mode", json.dumps(mode))
    if endpoints:
        cfg.insert_json5(endpoints_key, json.dumps(endpoints))
    if lease is not None:  # the session is dropped after this long without a word from it
        cfg.insert_json5("transport/link/tx/lease", json.dumps(max(1, round(lease * 1000))))
    return cfg


class Subscription:
    """Samples of one key expression, queued as ``(key, payload bytes)``."""

    def __init__(self, q: "queue.Queue[tuple[str, bytes]]", handle: object) -> None:
        self.queue = q
        self._handle = handle

    def recv(self, timeout: float | None = None) -> tuple[str, bytes] | None:
        """The next sample, or ``None`` after ``timeout`` seconds."""
        try:
            return self.queue.get(timeout=timeout)
        except queue.Empty:
            return None


class Channel:
    """A channel subscriber: :meth:`recv` blocks (GIL released) until a sample arrives."""

    def __init__(self, transport: "Transport", wake_key: str, sub: object) -> None:
        self._tx = transport
        self.wake_key = wake_key
        self._sub = sub

    def recv(self) -> bytes:
        """The next payload (blocking)."""
        return self._sub.recv().payload.to_bytes()  # type: ignore[attr-defined]

    def try_recv(self) -> bytes | None:
        """The next payload if one is queued, else ``None`` (never blocks)."""
        s = self._sub.try_recv()  # type: ignore[attr-defined]
        return None if s is None else s.payload.to_bytes()

    def wake(self) -> None:
        """Deliver an empty payload to this session's subscribers only (never over the
        network: a shared key's other subscribers must not see it), to unblock :meth:`recv`."""
        if not self._tx.closed:
            self._tx.session.put(self.wake_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)


class Offer:
    """A best-effort publisher for observers (:meth:`Transport.offer`)."""

    def __init__(self, pub: object) -> None:
        self._pub = pub

    def wanted(self) -> bool:
        """True while some session subscribes to this key (known from the router; a check
        costs about a microsecond), so a payload nobody reads need not even be made."""
        return bool(self._pub.matching_status.matching)  # type: ignore[attr-defined]

    def put(self, payload: bytes) -> None:
        self._pub.put(payload)  # type: ignore[attr-defined]


class Transport:
    """One zenoh session and the resources declared on it."""

    def __init__(self, cfg: zenoh.Config) -> None:
        self.session = zenoh.open(cfg)
        self._resources: list[object] = []
        self._pubs: dict[str, object] = {}
        self.closed = False

    @classmethod
    def client(cls, connect: str, config_file: str | None = None,
               lease: float | None = None) -> "Transport":
        """A client session of the router at ``connect`` (e.g. ``tcp/127.0.0.1:7447``);
        ``lease`` (s): its liveliness lease (zenoh's default, 10 s, if None)."""
        return cls(_config("client", "connect/endpoints", [connect] if connect else [], config_file,
                           lease=lease))

    @classmethod
    def router(cls, listen: str, config_file: str | None = None,
               lease: float | None = None, peers: list[str] | None = None) -> "Transport":
        """A router session listening on ``listen`` (admin space on; ``lease`` as for
        :meth:`client`) that also connects to the routers at ``peers``: routers linked so
        route every key between their clients (a swarm split over several routers).

        Not zenoh's ``transport/unicast/lowlatency`` mode: it was faster for small lockstep
        messages but cannot fragment, and a packed host's tick exceeds one batch (64 KiB).
        """
        cfg = _config("router", "listen/endpoints", [listen] if listen else [], config_file,
                      {"adminspace/enabled": True}, lease=lease)
        if peers:
            cfg.insert_json5("connect/endpoints", json.dumps(list(peers)))
        return cls(cfg)

    @classmethod
    def peer(cls, listen: list[str], connect: list[str]) -> "Transport":
        """A peer session: listening on ``listen`` and linked directly to the peers at
        ``connect``, no router between them (for measuring what the router hop costs)."""
        cfg = _config("peer", "listen/endpoints", list(listen), None)
        if connect:
            cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
        return cls(cfg)

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key`` (reliable, express: the lockstep waits for it)."""
        pub = self._pubs.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key, express=True, congestion_control=zenoh.CongestionControl.BLOCK
            )
            self._pubs[key] = pub
            self._resources.append(pub)
        pub.put(payload)

    def offer(self, key: str) -> Offer:
        """A publisher on ``key`` that never holds the sender back: congestion control DROP
        (a sample a congested link cannot take is dropped, not waited for) at priority
        DATA_LOW (behind the lockstep's traffic in every queue). For data that only observers
        read (the viewer's poses); the lockstep itself uses :meth:`put`."""
        pub = self.session.declare_publisher(
            key, express=True, congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.DATA_LOW)
        self._resources.append(pub)
        return Offer(pub)

    def subscribe(self, key: str, notify: Callable[[], None] | None = None) -> Subscription:
        """Queue every sample of ``key`` (may contain wildcards); then call ``notify()``."""
        q: "queue.Queue[tuple[str, bytes]]" = queue.Queue()

        def on_sample(s: zenoh.Sample) -> None:
            q.put((str(s.key_expr), s.payload.to_bytes()))
            if notify is not None:
                notify()

        sub = self.session.declare_subscriber(key, on_sample)
        self._resources.append(sub)
        return Subscription(q, sub)

    def subscribe_callback(self, key: str, on_payload: Callable[[bytes], None]) -> None:
        """Call ``on_payload(payload bytes)`` on zenoh's thread for every sample of ``key``
        (for a latest-value holder such as a driver's odometry; keep it short)."""
        sub = self.session.declare_subscriber(key, lambda s: on_payload(s.payload.to_bytes()))
        self._resources.append(sub)

    def connected(self) -> bool:
        """True while this session has a router to talk to (a client's link is up)."""
        return bool(list(self.session.info.routers_zid()))

    def channel(self, key: str, wake_key: str | None = None, capacity: int = 1024) -> "Channel":
        """Samples of ``key`` received by a blocking :meth:`Channel.recv` in the caller's thread.

        Cheaper than :meth:`subscribe` (no Python callback on zenoh's threads, no queue): for
        the one hot subscriber of a host or of the world. :meth:`Channel.wake` unblocks the
        receiver with an empty payload put on ``wake_key`` (default ``key``, which must then be
        concrete; a wildcard ``key`` needs a concrete ``wake_key`` it matches). ``capacity``
        samples wait at most (a full queue holds zenoh back: back-pressure, no loss).
        """
        sub = self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))
        self._resources.append(sub)
        return Channel(self, wake_key or key, sub)

    def latest(self, key: str, capacity: int = 1) -> "Channel":
        """Like :meth:`channel`, but a full queue drops its oldest sample instead of holding
        zenoh back: for observers (the viewer) that must never slow the run. ``try_recv``
        until ``None`` gives the newest of the last ``capacity`` samples."""
        sub = self.session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))
        self._resources.append(sub)
        return Channel(self, key, sub)

    def watch(self, key: str, notify: Callable[[], None] | None = None) -> Subscription:
        """Liveliness of ``key``: queued ``(token key, b"1")`` on appear, ``b"0"`` on loss.

        Tokens alive when the watch starts are reported too (history); ``notify()`` after each.
        """
        q: "queue.Queue[tuple[str, bytes]]" = queue.Queue()

        def on_sample(s: zenoh.Sample) -> None:
            q.put((str(s.key_expr), b"1" if s.kind == zenoh.SampleKind.PUT else b"0"))
            if notify is not None:
                notify()

        sub = self.session.liveliness().declare_subscriber(key, on_sample, history=True)
        self._resources.append(sub)
        return Subscription(q, sub)

    def token(self, key: str) -> None:
        """Declare a liveliness token (gone when the session closes or the process dies)."""
        self._resources.append(self.session.liveliness().declare_token(key))

    def serve(self, key: str, answer: Callable[[], bytes | None]) -> None:
        """Answer queries matching the concrete ``key`` with ``answer()`` (None = no reply).

        The reply is always on ``key`` itself, also for wildcard queries (``robot/*/state``).
        """

        def on_query(query: zenoh.Query) -> None:
            try:
                data = answer()
            except Exception as exc:  # a failing answer must not kill zenoh's thread
                query.reply_err(f"{type(exc).__name__}: {exc}".encode())
                return
            if data is not None:
                query.reply(key, data)

        self._resources.append(self.session.declare_queryable(key, on_query))

    def get(self, selector: str, timeout: float = 2.0) -> list[tuple[str, bytes]]:
        """Query ``selector``; ``(key, payload)`` of every successful reply."""
        out = []
        for reply in self.session.get(selector, timeout=timeout):
            if reply.ok is not None:
                out.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
        return out

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self.closed:
            return
        self.closed = True
        for res in reversed(self._resources):
            try:
                res.undeclare()  # type: ignore[attr-defined]
            except Exception:
                pass  # already gone with a dead router: closing the session still works
        self._resources.clear()
        self._pubs.clear()
        self.session.close()
