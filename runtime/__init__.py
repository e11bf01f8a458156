"""smartswarm's agent runtime: a Buzz-like VM with neighbours, virtual stigmergy, swarms
and barriers. Scripts import only from here::

    from runtime import Script, Robot

The names a script author needs: ``Script``, ``Robot``, ``Pose``, ``Neighbor``, ``Entry``,
``PayloadTooLarge``. Hosts and simulators: ``VM``, ``VMConfig``, ``TickIn``, ``TickOut``,
``Medium``, ``Delivery``, ``LocalSwarm``.

``Medium``, ``Delivery`` and ``LocalSwarm`` are imported on first use: they need scipy, and a
robot host process (one per robot, hundreds at once) must not pay scipy's import time and
memory in every process.
"""
from typing import TYPE_CHECKING, Any

from runtime.neighbors import Neighbor
from runtime.packet import PACKET_VERSION, MalformedPacket, PayloadTooLarge
from runtime.robot import Robot
from runtime.script import Pose, Script
from runtime.stigmergy import Entry
from runtime.vm import VM, TickIn, TickOut, VMConfig

if TYPE_CHECKING:
    from runtime.localsim import LocalSwarm
    from runtime.medium import Delivery, Medium

_LAZY = {"Medium": "runtime.medium", "Delivery": "runtime.medium", "LocalSwarm": "runtime.localsim"}

__all__ = ["Script", "Robot", "Pose", "Neighbor", "Entry", "PayloadTooLarge",
           "MalformedPacket", "PACKET_VERSION", "VM", "VMConfig", "TickIn", "TickOut",
           "Medium", "Delivery", "LocalSwarm"]


def __getattr__(name: str) -> Any:
    """The scipy-backed names, imported when first asked for (PEP 562)."""
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'runtime' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(mod), name)
    globals()[name] = value
    return value
