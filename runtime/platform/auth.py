"""Authenticated messages of a run, and the count of those dropped (docs/security.md).

The supervisor makes a per-run secret (:func:`new_key`) and hands it to its children in the
environment variable ``SMARTSWARM_RUN_KEY`` (:data:`ENV`, 64 hex digits); nothing writes it to
disk. Every message that changes the run (``tick``, ``act`` with its events and done, ``control``,
``progress``) travels as ``body + tag``: ``tag`` is the first 16 bytes of HMAC-SHA256 of
``body`` under a key derived from the secret and the message kind, so a tag of one kind never
passes for another. The body names its sender where that matters (an act's ``host``) and its
step (``t``), which receivers check against replays. A session on the router without the secret
can publish, but every receiver drops what it sends, counts it (:class:`Rejects`) and says so
on stderr at most once per kind per second.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import sys
import time
from typing import Mapping, TextIO

ENV = "SMARTSWARM_RUN_KEY"
TAG = 16  # bytes of tag after each body
KINDS = ("tick", "act", "control", "progress", "view")
LOG_EVERY = 1.0  # s between two log lines of one kind of message


class AuthError(ValueError):
    """No usable run secret (one-line message)."""


def new_key() -> str:
    """A fresh run secret: 32 random bytes as 64 hex digits (the value of :data:`ENV`)."""
    return secrets.token_hex(32)


def key_from_env(environ: Mapping[str, str] | None = None) -> bytes:
    """The run secret of :data:`ENV`; raises :class:`AuthError` if it is missing or malformed."""
    raw = (os.environ if environ is None else environ).get(ENV)
    if not raw:
        raise AuthError(f"{ENV}: not set; the supervisor gives its children the run's secret "
                        "(docs/security.md)")
    try:
        key = bytes.fromhex(raw)
    except ValueError:
        key = b""
    if len(key) < 16:
        raise AuthError(f"{ENV}: expected at least 32 hex digits")
    return key


def body(data: bytes) -> bytes | memoryview:
    """The body of a sealed message, its tag not checked: for read-only observers (the viewer)
    that show a run's traffic without its secret; nothing that commands a run uses this."""
    return memoryview(data)[:-TAG] if len(data) > TAG else data


class Sealer:
    """Seals and opens the messages of one run (one derived key per message kind)."""

    def __init__(self, key: bytes) -> None:
        self._keys = {k: hmac.digest(key, b"smartswarm/" + k.encode(), "sha256") for k in KINDS}

    def seal(self, kind: str, body: bytes) -> bytes:
        """``body`` with its tag appended."""
        return body + hmac.digest(self._keys[kind], body, "sha256")[:TAG]

    def open(self, kind: str, data: bytes) -> memoryview | None:
        """The body of ``data`` if its tag is right, else None (a view: no copy)."""
        if len(data) <= TAG:
            return None
        view = memoryview(data)
        body = view[:-TAG]
        good = hmac.digest(self._keys[kind], body, "sha256")[:TAG]
        return body if hmac.compare_digest(good, view[-TAG:]) else None


class Rejects:
    """Messages dropped by one receiver: ``counts[kind][why]`` (``why``: ``unauthenticated``,
    ``malformed``, ``wrong_robots``, ``replayed``), each said on ``log`` at most once per kind
    per :data:`LOG_EVERY` s."""

    def __init__(self, who: str, log: TextIO | None = None) -> None:
        self.who = who
        self.log = log
        self.counts: dict[str, dict[str, int]] = {}
        self._said: dict[str, float] = {}

    def add(self, kind: str, why: str, detail: str = "") -> None:
        per = self.counts.setdefault(kind, {})
        per[why] = per.get(why, 0) + 1
        now = time.monotonic()
        if now - self._said.get(kind, -LOG_EVERY) >= LOG_EVERY:
            self._said[kind] = now
            total = ", ".join(f"{n} {w}" for w, n in sorted(per.items()))
            print(f"{self.who}: dropped {why} {kind}{': ' + detail if detail else ''} "
                  f"({kind} dropped so far: {total})", file=self.log or sys.stderr, flush=True)

    def total(self, kind: str | None = None) -> int:
        kinds = [kind] if kind is not None else list(self.counts)
        return sum(sum(self.counts.get(k, {}).values()) for k in kinds)


def merge(*parts: Mapping[str, Mapping[str, int]]) -> dict[str, dict[str, int]]:
    """The sum of several ``{kind: {why: count}}`` maps (sorted keys)."""
    out: dict[str, dict[str, int]] = {}
    for part in parts:
        for kind, per in part.items():
            dst = out.setdefault(kind, {})
            for why, n in per.items():
                dst[why] = dst.get(why, 0) + int(n)
    return {k: dict(sorted(v.items())) for k, v in sorted(out.items())}
