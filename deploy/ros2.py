"""The ``ros2`` driver and the fake ROS 2 robot: a ROS 2 robot on the Zenoh RMW (rmw_zenoh).

The driver publishes ``geometry_msgs/msg/Twist`` on ``<namespace>/cmd_vel`` and reads
``nav_msgs/msg/Odometry`` from ``<namespace>/odom``, through zenoh-ros2-sdk (extra ``[ros2]``):
it does the CDR encoding (rosbags), rmw_zenoh's key expressions
(``<domain>/<topic>/<type>/<type hash>``) and attachments, and declares the discovery
liveliness tokens, so the robot process shows up in ``ros2 topic list`` / ``ros2 node list``
on the robot. The message definitions are shipped (``deploy/ros2_msgs/``) and passed
explicitly; the SDK's download of missing definitions from the network is disabled (it raises).

The script's ``goto`` vector (vx, vy) m/s in the robot frame becomes wheel speeds by the
Khepera IV's Buzz mapping (``world.physics.khepera_wheels``, within the wheel speed limit) and
then the Twist a differential drive takes: ``linear.x = (left + right) / 2`` m/s,
``angular.z = (right - left) / wheel base`` rad/s. The odometry's pose is read as x, y and the
yaw of its quaternion; ROS odometry starts at zero, so such a robot's config says
``frame = "start"``.

:class:`Ros2Robot` is the other end, for ``smartswarm fake-robot --protocol ros2``.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Callable

import numpy as np

from deploy.drivers import LatestOdometry
from world.physics import KHEPERA_WHEEL_BASE, khepera_wheels

try:
    import zenoh_ros2_sdk as _sdk_module
    from zenoh_ros2_sdk import message_registry as _registry_module
except ImportError as exc:  # the [ros2] extra is not installed
    raise ImportError(f"the ros2 driver needs zenoh-ros2-sdk ({exc})") from None

MSG_DIR = Path(__file__).with_name("ros2_msgs")
CLIENT_CONFIG = Path(__file__).parent / "zenoh" / "ros2-client.json5"
TWIST = "geometry_msgs/msg/Twist"
ODOMETRY = "nav_msgs/msg/Odometry"


def _no_fetch(*args: object, **kwargs: object) -> None:
    raise RuntimeError("zenoh-ros2-sdk asked for a message definition that is not shipped in "
                       "deploy/ros2_msgs (nothing is fetched from the network)")


def setup(zenoh_config: str | None = None) -> None:
    """Point the SDK at the shipped definitions and forbid fetching any; the SDK session's
    config (before it opens) is ``zenoh_config`` (a zenoh JSON5 file, e.g. TLS), by default
    ``deploy/zenoh/ros2-client.json5`` (a client of the robot's router)."""
    for name in ("get_message_file_path", "clone_to_cache"):
        if hasattr(_registry_module, name):
            setattr(_registry_module, name, _no_fetch)
    reg = _registry_module._registry
    if reg is None or Path(reg.messages_dir) != MSG_DIR:
        _registry_module._registry = _registry_module.MessageRegistry(str(MSG_DIR))
    os.environ["ZENOH_SESSION_CONFIG_URI"] = zenoh_config or str(CLIENT_CONFIG)


def definition(msg_type: str) -> str:
    """The shipped definition of ``msg_type`` ("pkg/msg/Name")."""
    pkg, _, name = msg_type.split("/")
    return (MSG_DIR / pkg / "msg" / f"{name}.msg").read_text()


def router_of(connect: str | None) -> tuple[str, int]:
    """``(host, port)`` of a ``tcp/HOST:PORT`` endpoint (what the SDK's session takes)."""
    ep = connect or "tcp/127.0.0.1:7447"
    proto, _, addr = ep.partition("/")
    host, _, port = addr.rpartition(":")
    if proto != "tcp" or not host or not port.isdigit():
        raise ValueError(f"driver_connect: {ep!r}; accepted: tcp/HOST:PORT (a TLS link goes in "
                         "driver_zenoh_config)")
    return host.strip("[]"), int(port)


def topic(namespace: str, name: str) -> str:
    """``/<namespace>/<name>`` (just ``/<name>`` without a namespace)."""
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


def yaw(q: object) -> float:
    """The yaw (rad) of a quaternion with fields x, y, z, w."""
    x, y, z, w = q.x, q.y, q.z, q.w  # type: ignore[attr-defined]
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def register(host: str, port: int, *msg_types: str) -> None:
    """Register ``msg_types`` and every type they use (from the shipped definitions) in the
    SDK session's type store, so nested messages can be built and (de)serialized."""
    from rosbags.typesys import get_types_from_msg
    from zenoh_ros2_sdk.session import ZenohSession
    from zenoh_ros2_sdk.utils import load_dependencies_recursive

    session = ZenohSession.get_instance(host, port)
    reg = _registry_module.get_registry()
    types: dict = {}
    for t in msg_types:
        for name, text in {**load_dependencies_recursive(t, definition(t), reg),
                           t: definition(t)}.items():
            types.update(get_types_from_msg(text, name))
    session.store.register(types)


def _types(store: object, *names: str) -> list:
    return [store.types[n] for n in names]  # type: ignore[attr-defined]


def _close_session() -> None:
    from zenoh_ros2_sdk.session import ZenohSession

    if ZenohSession._instance is not None:
        ZenohSession._instance.close()


class Ros2Driver(LatestOdometry):
    """Twist out on ``cmd_vel``, Odometry in from ``odom`` (see the module doc)."""

    name = "ros2"

    def __init__(self, *, connect: str | None, zenoh_config: str | None = None,
                 namespace: str = "", frame: str = "start",
                 origin: tuple[float, float, float] = (0.0, 0.0, 0.0), vmax: float = 0.10) -> None:
        super().__init__(frame, origin)
        self.host, self.port = router_of(connect)
        self.zenoh_config = zenoh_config
        self.namespace, self.vmax = namespace, vmax
        self.turn = np.zeros(1, np.int8)
        self.pub = self.sub = None

    def open(self) -> None:
        setup(self.zenoh_config)
        node = f"smartswarm_{self.namespace.strip('/') or 'robot'}"
        register(self.host, self.port, TWIST, ODOMETRY)
        self.sub = _sdk_module.ROS2Subscriber(
            topic(self.namespace, "odom"), ODOMETRY, self._on_odom, msg_definition=definition(ODOMETRY),
            node_name=node, router_ip=self.host, router_port=self.port)
        self.pub = _sdk_module.ROS2Publisher(
            topic(self.namespace, "cmd_vel"), TWIST, msg_definition=definition(TWIST),
            node_name=node, router_ip=self.host, router_port=self.port)
        self.Vector3, = _types(self.pub.session_mgr.store, "geometry_msgs/msg/Vector3")

    def _on_odom(self, msg: object) -> None:
        try:
            p = msg.pose.pose  # type: ignore[attr-defined]
            pose = (float(p.position.x), float(p.position.y), yaw(p.orientation))
            if not all(math.isfinite(v) for v in pose):
                raise ValueError("not finite")
        except (AttributeError, ValueError, TypeError):
            self.malformed += 1
            return
        self._take(pose)

    def twist(self, vx: float, vy: float) -> tuple[float, float]:
        """The (linear.x m/s, angular.z rad/s) of the goto vector (vx, vy)."""
        left, right = khepera_wheels(np.array([[vx, vy]], np.float64), self.turn, self.vmax)
        return float(0.5 * (left[0] + right[0])), float((right[0] - left[0]) / KHEPERA_WHEEL_BASE)

    def command(self, vx: float, vy: float) -> None:
        if self.pub is None:
            return
        v, w = self.twist(vx, vy)
        V = self.Vector3
        self.pub.publish(linear=V(x=v, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=w))

    def stop(self) -> None:
        if self.pub is not None:
            V = self.Vector3
            self.pub.publish(linear=V(x=0.0, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.0))

    def close(self) -> None:
        try:
            self.stop()
        finally:
            for end in (self.pub, self.sub):
                if end is not None:
                    end.close()
            _close_session()


class Ros2Robot:
    """The robot's side of :class:`Ros2Driver` (a fake ROS 2 robot): takes Twist on
    ``cmd_vel``, publishes Odometry on ``odom`` (frame ``odom``, child ``base_link``)."""

    def __init__(self, connect: str | None, namespace: str) -> None:
        setup()
        host, port = router_of(connect)
        node = f"fake_{namespace.strip('/') or 'robot'}"
        register(host, port, TWIST, ODOMETRY)
        self._on: Callable[[float, float], None] | None = None
        self.pub = _sdk_module.ROS2Publisher(
            topic(namespace, "odom"), ODOMETRY, msg_definition=definition(ODOMETRY),
            node_name=node, router_ip=host, router_port=port)
        self.sub = _sdk_module.ROS2Subscriber(
            topic(namespace, "cmd_vel"), TWIST, self._twist, msg_definition=definition(TWIST),
            node_name=node, router_ip=host, router_port=port)
        (self.Header, self.Time, self.PoseWC, self.Pose, self.Point, self.Quat, self.TwistWC,
         self.Twist, self.Vector3) = _types(
            self.pub.session_mgr.store, "std_msgs/msg/Header", "builtin_interfaces/msg/Time",
            "geometry_msgs/msg/PoseWithCovariance", "geometry_msgs/msg/Pose",
            "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion",
            "geometry_msgs/msg/TwistWithCovariance", TWIST, "geometry_msgs/msg/Vector3")

    def on_twist(self, fn: Callable[[float, float], None]) -> None:
        """Call ``fn(linear.x m/s, angular.z rad/s)`` for every Twist received."""
        self._on = fn

    def _twist(self, msg: object) -> None:
        if self._on is not None:
            self._on(float(msg.linear.x), float(msg.angular.z))  # type: ignore[attr-defined]

    def publish_odometry(self, stamp: float, pose: list[float], v: float, w: float) -> None:
        """One Odometry message: pose (x m, y m, theta rad) and body velocities."""
        sec = int(stamp)
        th = pose[2]
        cov = np.zeros(36, np.float64)
        V = self.Vector3
        self.pub.publish(
            header=self.Header(stamp=self.Time(sec=sec, nanosec=int((stamp - sec) * 1e9)),
                               frame_id="odom"),
            child_frame_id="base_link",
            pose=self.PoseWC(pose=self.Pose(
                position=self.Point(x=pose[0], y=pose[1], z=0.0),
                orientation=self.Quat(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2))),
                covariance=cov),
            twist=self.TwistWC(twist=self.Twist(linear=V(x=v, y=0.0, z=0.0),
                                                angular=V(x=0.0, y=0.0, z=w)), covariance=cov))

    def close(self) -> None:
        for end in (self.pub, self.sub):
            end.close()
