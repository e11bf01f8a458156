"""smartswarm's agent runtime: a Buzz-like VM with neighbours, virtual stigmergy, swarms
and barriers. Scripts import only from here::

    from runtime import Script, Robot

The names a script author needs: ``Script``, ``Robot``, ``Pose``, ``Neighbor``, ``Entry``,
``PayloadTooLarge``. Hosts and simulators: ``VM``, ``VMConfig``, ``TickIn``, ``TickOut``,
``Medium``, ``Delivery``, ``LocalSwarm``.
"""
from runtime.localsim import LocalSwarm
from runtime.medium import Delivery, Medium
from runtime.neighbors import Neighbor
from runtime.packet import PACKET_VERSION, MalformedPacket, PayloadTooLarge
from runtime.robot import Robot
from runtime.script import Pose, Script
from runtime.stigmergy import Entry
from runtime.vm import VM, TickIn, TickOut, VMConfig

__all__ = ["Script", "Robot", "Pose", "Neighbor", "Entry", "PayloadTooLarge",
           "MalformedPacket", "PACKET_VERSION", "VM", "VMConfig", "TickIn", "TickOut",
           "Medium", "Delivery", "LocalSwarm"]
