"""A msgpack decoder for zenoh-cli: ``zenoh subscribe -k 'smartswarm/**' --decoder msgpack``.

Installed with the ``[tools]`` extra, which pulls zenoh-cli and registers
:func:`decode_msgpack` under its ``zenoh_cli.codecs.decoders`` entry point. Every smartswarm
payload is msgpack (``"v": 1`` maps); this renders one as a line of JSON. Byte fields are
shown readably: a byte string that is itself a msgpack map (a script packet inside a beacon)
is decoded in place; packed arrays (ids, poses, commands) as ``{"bytes": N, "f32": [...]}``
(the little-endian view: ``i32`` for ids, ``f64`` for the lockstep poses, else ``f32``;
at most 16 values) and
anything else as hex. An empty payload (a local wake) prints ``(empty)``.
"""
from __future__ import annotations

import json
import struct
from typing import Any

import msgpack

_SHOW = 16  # values shown of a packed array at most
_INT32 = ("ids", "send")  # packed int32 fields (robot ids, indices); the rest are floats
_FLOAT64 = ("xy", "theta")  # packed float64 fields of the lockstep state


def _readable(obj: Any, name: str = "") -> Any:
    if isinstance(obj, (bytes, bytearray)):
        raw = bytes(obj)
        try:
            inner = msgpack.unpackb(raw, raw=False, strict_map_key=False)
            if isinstance(inner, dict):
                return _readable(inner)
        except Exception:  # not msgpack: a packed array or opaque bytes
            pass
        if raw and name in _FLOAT64 and len(raw) % 8 == 0:
            vals = struct.unpack(f"<{min(len(raw) // 8, _SHOW)}d", raw[:8 * _SHOW])
            return {"bytes": len(raw), "f64": [round(v, 6) for v in vals]}
        if raw and len(raw) % 4 == 0:
            code, tag = ("i", "i32") if name in _INT32 else ("f", "f32")
            vals = struct.unpack(f"<{min(len(raw) // 4, _SHOW)}{code}", raw[:4 * _SHOW])
            return {"bytes": len(raw), tag: [v if code == "i" else round(v, 6) for v in vals]}
        return {"bytes": len(raw), "hex": raw[:64].hex()}
    if isinstance(obj, dict):
        return {str(k): _readable(v, str(k)) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_readable(v) for v in obj]
    return obj


def decode_msgpack(key: str, value: bytes) -> str:
    """zenoh-cli decoder: the msgpack payload ``value`` of ``key`` as one line of JSON."""
    if not value:
        return "(empty)"
    try:
        obj = msgpack.unpackb(value, raw=False, strict_map_key=False)
    except msgpack.ExtraData as extra:  # a sealed message (docs/security.md): the body, then its tag
        obj = extra.unpacked
    except Exception as exc:  # not msgpack: say so, show the start of it
        return json.dumps({"not_msgpack": type(exc).__name__, "hex": value[:64].hex()})
    return json.dumps(_readable(obj), separators=(",", ":"), default=str)
