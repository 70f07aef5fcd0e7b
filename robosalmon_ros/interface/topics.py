"""The graph's topics and services, defined once: name, message type, QoS (architecture.md §3).

Names are relative (they resolve in the node's namespace) unless they start with '/'. The
nodes, the mission's collector, the recorder, the report, replay-check and the command-line
tools all take names, types and QoS from here.
"""

import functools
import importlib
import os
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# latched: a reader that comes late still gets the last message (waypoints: a late guidance
# node still gets the mission; robot_description, as robot_state_publisher offers it)
LATCHED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST, depth=1,
)
WAYPOINTS_QOS = LATCHED_QOS
# odom, tail/*, guidance/*, env/current: reliable and keep-all, so nothing on its way to a file is
# dropped (a slow reader back-pressures the writer instead)
STREAM_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_ALL, depth=1000,
)
# the world clock's grants and the plants' ready ticks: latched (a plant matched late still
# gets the last), and deep enough that a burst from a stray publisher cannot push the real
# grant out of a reader's history before it is taken
TICK_GATE_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST, depth=100,
)
CLOCK_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10,
)
# requests to a service or an action's goal, cancel and result services: a burst of up to this
# many is answered (rclpy's default, 10, lost 39 of a burst of 50 goals unanswered); guidance
# rejects goals beyond GOALS_QUEUED_MAX
REQUEST_QUEUE_DEPTH = 100
REQUEST_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
    depth=REQUEST_QUEUE_DEPTH,
)
# follow_waypoints goals accepted and not yet finished (each new one preempts the last)
GOALS_QUEUED_MAX = 10
# what only a viewer reads (tail/joint_states, markers): keep-last, so a slow viewer loses old
# samples instead of holding the writer (a keep-last writer never waits for a reader)
VIEW_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST, depth=10,
)
# every node reports at 1 Hz and at once on a change: a reader keeps a burst of them
DIAGNOSTICS_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100,
)


@dataclass(frozen=True)
class Topic:
    """One topic of the graph: its name, its ROS type (``pkg/msg/Type``) and QoS."""

    name: str
    type_name: str
    qos: QoSProfile
    description: str

    @property
    def msg_type(self) -> Any:
        """The message class (imported on first use)."""
        return interface_class(self.type_name)


_IDENTIFIER = re.compile(r'[A-Za-z][A-Za-z0-9_]*')


@functools.cache
def interface_packages() -> frozenset[str]:
    """The ROS interface packages installed here: those the ament index lists under
    ``rosidl_interfaces``, in this interpreter's prefix and every prefix of AMENT_PREFIX_PATH."""
    prefixes = [sys.prefix, *os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)]
    found: set[str] = set()
    for prefix in filter(None, prefixes):
        index = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'rosidl_interfaces'
        if index.is_dir():
            found.update(entry.name for entry in index.iterdir())
    return frozenset(found)


@functools.cache
def interface_class(type_name: str) -> Any:
    """The Python class of an installed ROS interface ``pkg/msg/Type`` (or ``srv``, ``action``).

    Only a package the ament index lists as an interface package is imported: a type name
    read from a file (a bag's schema) never decides which module runs.

    Raises:
        ImportError, AttributeError, ValueError: not an installed interface, or not a name.
    """
    pkg, kind, name = type_name.split('/')
    if kind not in ('msg', 'srv', 'action') or not (
            _IDENTIFIER.fullmatch(pkg) and _IDENTIFIER.fullmatch(name)):
        raise ValueError(f'{type_name!r} is not a ROS interface name (pkg/msg/Type)')
    if pkg not in interface_packages():
        raise ImportError(f'{pkg} is not an installed ROS interface package')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


ODOM = Topic('odom', 'nav_msgs/msg/Odometry', STREAM_QOS,
             "the plant's state, map (ENU) / base_link (FLU); the lock-step tick")
SERVO_SETPOINT = Topic('tail/servo_setpoint', 'sensor_msgs/msg/JointState', STREAM_QOS,
                       'servo setpoint (joint tail_servo, rad, rad/s)')
SERVO_MEASURED = Topic('tail/servo_measured', 'sensor_msgs/msg/JointState', STREAM_QOS,
                       'the servo shaft as the PIC measures it')
TAIL_STATE = Topic('tail/state', 'robosalmon_msgs/msg/TailState', STREAM_QOS,
                   'servo, joints, fin and forces of the simulated tail')
TAIL_WRENCH = Topic('tail/wrench', 'geometry_msgs/msg/WrenchStamped', STREAM_QOS,
                    "the tail's force and moment on the body (base_link)")
TAIL_COMMAND = Topic('tail/command', 'robosalmon_msgs/msg/TailCommand', STREAM_QOS,
                     'tail-beat frequency, amplitude and centre-line offset')
CURRENT = Topic('env/current', 'geometry_msgs/msg/TwistStamped', STREAM_QOS,
                'the ocean current (map)')
HEADING_REFERENCE = Topic('guidance/heading_reference', 'robosalmon_msgs/msg/HeadingReference',
                          STREAM_QOS, 'the heading to hold (ENU)')
GUIDANCE_STATUS = Topic('guidance/status', 'robosalmon_msgs/msg/GuidanceStatus', STREAM_QOS,
                        "the mission's state, active waypoint, distance and cross-track")
CONTROLLER_STATE = Topic('controller/state', 'robosalmon_msgs/msg/ControllerState', STREAM_QOS,
                         'error, sliding surface or integrator, mode')
WAYPOINTS = Topic('waypoints', 'nav_msgs/msg/Path', WAYPOINTS_QOS,
                  'the mission (map, ENU); latched')
IMU = Topic('imu/data', 'sensor_msgs/msg/Imu', STREAM_QOS, 'heading sensor of the PIC')
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', CLOCK_QOS,
              'sim time, from the plant (or the world clock, for several fish)')
# several fish in lock-step (plant parameter time_master: world): each plant says when it is
# ready to start a tick, and the world clock grants a tick once every plant is ready for it
WORLD_TICK = Topic('/world/tick', 'rosgraph_msgs/msg/Clock', TICK_GATE_QOS,
                   "the world clock's grant: the plants (time_master world) start this tick")
TICK_READY = Topic('sim/ready', 'rosgraph_msgs/msg/Clock', TICK_GATE_QOS,
                   'the plant has integrated up to this tick and waits for its grant (time_master '
                   'world)')
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', DIAGNOSTICS_QOS,
                    'one status per node, 1 Hz and on a change of level')
ROBOT_DESCRIPTION = Topic('robot_description', 'std_msgs/msg/String', LATCHED_QOS,
                          "the fish's URDF (urdf/robosalmon.urdf); latched")
JOINT_STATES = Topic('tail/joint_states', 'sensor_msgs/msg/JointState', VIEW_QOS,
                     "the URDF's 10 tail joints (rad), for robot_state_publisher; only while "
                     'read')
MARKERS = Topic('markers', 'visualization_msgs/msg/MarkerArray', VIEW_QOS,
                'waypoints, acceptance circles and the track (map); only while read')

TOPICS = (ODOM, SERVO_SETPOINT, SERVO_MEASURED, TAIL_STATE, TAIL_WRENCH, TAIL_COMMAND, CURRENT,
          HEADING_REFERENCE, GUIDANCE_STATUS, CONTROLLER_STATE, WAYPOINTS, IMU, CLOCK,
          DIAGNOSTICS, ROBOT_DESCRIPTION, JOINT_STATES, MARKERS, WORLD_TICK, TICK_READY)
BY_NAME = {t.name: t for t in TOPICS}


def registry_topic(resolved: str) -> Topic | None:
    """The registry topic a resolved name is (``/fish1/tail/state`` is ``tail/state`` in
    namespace ``/fish1``), or None."""
    for topic in TOPICS:
        if resolved == topic.name if topic.name.startswith('/') else (
                resolved == '/' + topic.name or resolved.endswith('/' + topic.name)):
            return topic
    return None


# the world's topics: one for every vehicle (a tool that takes one vehicle's topics keeps these)
WORLD_TOPICS = (CLOCK, DIAGNOSTICS, WORLD_TICK)


# the lock-step handshake of several fish: no data, and played into a running world they would
# grant its ticks; a replay leaves them out unless they are asked for by name
TICK_GATES = (WORLD_TICK, TICK_READY)
# the topics that make a namespace a vehicle's: its state (simulated, or the real fish's sensors)
VEHICLE_TOPICS = (ODOM, IMU, SERVO_MEASURED)


def in_namespace(name: str, namespace: str | None) -> bool:
    """A topic of ``namespace`` (None: any); a namespace holds the names under it."""
    if namespace is None:
        return True
    return name.startswith(namespace.rstrip('/') + '/')


def namespaces_with(names: Iterable[str], suffix: str) -> list[str]:
    """The namespaces of the topics in ``names`` that end in ``/suffix``."""
    tail = '/' + suffix
    return sorted({name[:-len(tail)] or '/' for name in names if name.endswith(tail)})


def vehicles_in(names: Iterable[str]) -> list[str]:
    """The vehicles' namespaces among topic ``names``: those with odom, else imu/data, else
    tail/servo_measured."""
    names = list(names)
    for topic in VEHICLE_TOPICS:
        found = namespaces_with(names, topic.name)
        if found:
            return found
    return []


def vehicle_topics(names: Iterable[str], namespace: str | None) -> list[str]:
    """The names of ``namespace``'s vehicle (None: all): under it, and not under another
    vehicle nested in it (``/fleet`` and ``/fleet/fish1``)."""
    names = list(names)
    if namespace is None:
        return names
    nested = [v for v in vehicles_in(names) if v != namespace and in_namespace(v, namespace)]
    return [n for n in names if in_namespace(n, namespace)
            and not any(in_namespace(n, v) for v in nested)]


def of_vehicles(names: Iterable[str], namespaces: Sequence[str]) -> set[str]:
    """The names among ``names`` that are of the vehicles ``namespaces`` (not of a vehicle
    nested in one) or of the world (/clock, /diagnostics, /world/tick); all of them for no
    ``namespaces``."""
    names = list(names)
    if not namespaces:
        return set(names)
    world = {t.name for t in WORLD_TOPICS}
    return {n for n in names if n in world}.union(
        *(vehicle_topics(names, ns) for ns in namespaces))


# one publisher each in a graph (architecture.md §3): the lock-step streams and the clocks
SINGLE_WRITER = tuple(t for t in TOPICS
                      if t.qos is STREAM_QOS or t in (CLOCK, WORLD_TICK, TICK_READY))


@dataclass(frozen=True)
class Service:
    """A service or action of the graph."""

    name: str
    type_name: str
    description: str

    @property
    def srv_type(self) -> Any:
        """The service or action class (imported on first use)."""
        return interface_class(self.type_name)


SIM_START = Service('sim/start', 'std_srvs/srv/Trigger', 'start tick 0 (start: on_request)')
HARDWARE_ENABLE = Service('hardware/enable', 'std_srvs/srv/SetBool', 'servo power on or off')
FOLLOW_WAYPOINTS = Service('follow_waypoints', 'robosalmon_msgs/action/FollowWaypoints',
                           'a mission as an action, with feedback')
SERVICES = (SIM_START, HARDWARE_ENABLE, FOLLOW_WAYPOINTS)


@dataclass(frozen=True)
class LiveChannel:
    """A channel of the live view that is no ROS topic: the Foxglove bridge makes it
    (foxglove schema ``schema_name``, protobuf), named ``<namespace>/<name>``."""

    name: str
    schema_name: str
    description: str


TRANSFORMS = LiveChannel('transforms', 'foxglove.FrameTransforms',
                         'map -> <vehicle>/base_link -> the 10 tail links -> <vehicle>/fin')
SCENE = LiveChannel('scene', 'foxglove.SceneUpdate',
                    'hull, tail links, waypoints with acceptance circles, the track')
LIVE_CHANNELS = (TRANSFORMS, SCENE)


def qualified(namespace: str, name: str) -> str:
    """``name`` resolved in ``namespace`` (an absolute name stays as it is)."""
    if name.startswith('/'):
        return name
    return f'{namespace.rstrip("/")}/{name}'
