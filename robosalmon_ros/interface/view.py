"""What a viewer is shown of a vehicle: the mission's waypoints, the track so far, and the ROS
messages for RViz (``tail/joint_states``, ``markers``). The Foxglove scene (live/scene.py) is
drawn from the same :class:`ViewState`.

Positions are ENU ``map`` (x east, y north), metres.
"""

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from robosalmon_ros.core.errors import GuidanceError
from robosalmon_ros.core.frames import ned_to_enu_position
from robosalmon_ros.core.units import NS_PER_S
from robosalmon_ros.interface import wire
from robosalmon_ros.interface.messages import WORLD_FRAME, waypoints_from_path

TRACK_SPACING_M = 0.1  # a track point every this far
TRACK_POINTS_MAX = 5_000  # the oldest go first beyond this (500 m at the spacing)
CIRCLE_SEGMENTS = 48
CIRCLES_MAX = 100  # acceptance circles drawn (of the first waypoints)
WAYPOINTS_MAX = 1_000  # waypoints drawn (a path may hold 10 000: drawing them all every
# half second would cost the plant's executor its speed)
MAX_COORDINATE_M = 1e6  # as the scenario's waypoint range: beyond it, a point is not drawn


@dataclass
class ViewState:
    """The waypoints (ENU, m), their acceptance radius (m) and the track."""

    acceptance_radius_m: float
    waypoints: tuple[tuple[float, float], ...] = ()
    track: deque[tuple[float, float]] = field(
        default_factory=lambda: deque(maxlen=TRACK_POINTS_MAX))
    changed: bool = True  # since the markers were last built

    def add_position(self, x_m: float, y_m: float) -> None:
        """Extend the track (a point once the vehicle moved TRACK_SPACING_M); a non-finite or
        absurd position is not drawn."""
        if not (math.isfinite(x_m) and math.isfinite(y_m)
                and abs(x_m) < MAX_COORDINATE_M and abs(y_m) < MAX_COORDINATE_M):
            return
        if self.track:
            last = self.track[-1]
            if math.hypot(x_m - last[0], y_m - last[1]) < TRACK_SPACING_M:
                return
        self.track.append((x_m, y_m))
        self.changed = True

    def set_path(self, msg: Any) -> str:
        """Draw the waypoints of a nav_msgs/Path, when guidance would take it (the same check,
        messages.waypoints_from_path) and every point is within MAX_COORDINATE_M; the first
        WAYPOINTS_MAX of them. Returns why a path is not drawn ('' when it is); the drawing
        then stays as it was."""
        try:
            waypoints = waypoints_from_path(msg)
        except GuidanceError as exc:
            return str(exc)
        points = tuple(ned_to_enu_position(w.north_m, w.east_m, 0.0)[:2] for w in waypoints)
        if not all(abs(v) < MAX_COORDINATE_M for p in points for v in p):
            return f'a waypoint lies beyond {MAX_COORDINATE_M:g} m'
        self.waypoints = points[:WAYPOINTS_MAX]
        self.changed = True
        return ''


def circle(x_m: float, y_m: float, radius_m: float) -> list[tuple[float, float]]:
    """A closed polygon around (x, y)."""
    return [(x_m + radius_m * math.cos(2 * math.pi * i / CIRCLE_SEGMENTS),
             y_m + radius_m * math.sin(2 * math.pi * i / CIRCLE_SEGMENTS))
            for i in range(CIRCLE_SEGMENTS + 1)]


def joint_states_bytes(names: tuple[str, ...], angles_rad: tuple[float, ...], stamp_ns: int
                       ) -> bytes:
    """Serialized ``tail/joint_states``: the URDF's tail joints at ``angles_rad``."""
    return wire.encode_joint_state(stamp_ns, names, tuple(float(a) for a in angles_rad))


def markers(view: ViewState, namespace: str, stamp_ns: int) -> Any:
    """visualization_msgs/MarkerArray of ``view`` in ``map``: the waypoints (spheres), their
    acceptance circles (one line strip each) and the track (a line strip). Marker namespaces
    carry the vehicle's namespace, so several fish share one RViz; each array first deletes
    the namespace's earlier markers (a shorter new mission leaves none behind)."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    stamp = Time(sec=sec, nanosec=nanosec)
    prefix = namespace.strip('/')

    def marker(ns: str, marker_id: int, kind: int, rgba: tuple[float, float, float, float],
               width_m: float, points: list[tuple[float, float]]) -> Marker:
        out = Marker()
        out.header.frame_id = WORLD_FRAME
        out.header.stamp = stamp
        out.ns = f'{prefix}/{ns}'
        out.id = marker_id
        out.type = kind
        out.action = Marker.ADD
        out.pose.orientation.w = 1.0
        out.scale.x = out.scale.y = out.scale.z = width_m
        out.color.r, out.color.g, out.color.b, out.color.a = rgba
        out.points = [Point(x=x, y=y, z=0.0) for x, y in points]
        return out

    clear = Marker()
    clear.header.frame_id = WORLD_FRAME
    clear.action = Marker.DELETEALL
    clear.ns = f'{prefix}/waypoints'
    items = [clear]
    if view.waypoints:
        items.append(marker('waypoints', 0, Marker.SPHERE_LIST, (1.0, 0.8, 0.1, 1.0), 0.15,
                            list(view.waypoints)))
    for i, (x, y) in enumerate(view.waypoints[:CIRCLES_MAX]):
        items.append(marker('acceptance', i, Marker.LINE_STRIP, (1.0, 0.8, 0.1, 0.6), 0.02,
                            circle(x, y, view.acceptance_radius_m)))
    if len(view.track) >= 2:
        items.append(marker('track', 0, Marker.LINE_STRIP, (0.2, 0.6, 1.0, 1.0), 0.03,
                            list(view.track)))
    return MarkerArray(markers=items)
