"""The live view's Foxglove-native messages of one vehicle: its frame transforms
(``<ns>/transforms``) and its 3D scene (``<ns>/scene``).

Frames carry the vehicle's name (``fish1/base_link``, ``fish1/tail_link_3``, ``fish1/fin``);
``map`` is shared, so several fish share one scene. The chain below base_link is the URDF's
(interface/robot.py ``chain``), at the joint angles of ``tail/state``. The hull is drawn as
the model's prolate spheroid, the tail links and the fin as boxes in their own frames (Foxglove
primitives: no mesh file to ship), the waypoints with their acceptance circles and the track in
``map``.
"""

import math
from collections.abc import Sequence

from foxglove.messages import (
    Color,
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.interface.messages import WORLD_FRAME
from robosalmon_ros.interface.robot import (
    BASE_LINK,
    FIN_THICKNESS_M,
    LINK_HEIGHT_M,
    chain,
)
from robosalmon_ros.interface.view import CIRCLES_MAX, ViewState, circle

HULL = Color(r=0.55, g=0.6, b=0.65, a=0.55)
TAIL = Color(r=0.8, g=0.45, b=0.3, a=1.0)
FIN = Color(r=0.85, g=0.3, b=0.25, a=1.0)
WAYPOINT = Color(r=1.0, g=0.8, b=0.1, a=1.0)
TRACK = Color(r=0.2, g=0.6, b=1.0, a=1.0)


def vehicle_name(namespace: str) -> str:
    """The frame prefix of a vehicle: its namespace without the leading '/'
    (``/fleet/fish1`` -> ``fleet/fish1``)."""
    return namespace.strip('/') or 'robosalmon'


def frame(namespace: str, link: str) -> str:
    return f'{vehicle_name(namespace)}/{link}'


def _stamp(stamp_ns: int) -> Timestamp:
    sec, nsec = divmod(max(int(stamp_ns), 0), 1_000_000_000)
    return Timestamp(sec, nsec)


def _yaw(yaw_rad: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw_rad / 2), w=math.cos(yaw_rad / 2))


def transforms(vehicle: VehicleParams, namespace: str, stamp_ns: int,
               position_m: tuple[float, float, float],
               orientation: tuple[float, float, float, float],
               joint_angles_rad: Sequence[float]) -> FrameTransforms:
    """map -> base_link (the odom pose, ENU/FLU: ``orientation`` x, y, z, w) -> tail links ->
    fin (``joint_angles_rad``, root first, positive to starboard)."""
    stamp = _stamp(stamp_ns)
    qx, qy, qz, qw = orientation
    out = [FrameTransform(timestamp=stamp, parent_frame_id=WORLD_FRAME,
                          child_frame_id=frame(namespace, BASE_LINK),
                          translation=Vector3(x=position_m[0], y=position_m[1], z=position_m[2]),
                          rotation=Quaternion(x=qx, y=qy, z=qz, w=qw))]
    for i, joint in enumerate(chain(vehicle)):
        yaw = joint.yaw_rad + (float(joint_angles_rad[i]) if joint.revolute else 0.0)
        out.append(FrameTransform(timestamp=stamp, parent_frame_id=frame(namespace, joint.parent),
                                  child_frame_id=frame(namespace, joint.child),
                                  translation=Vector3(x=joint.x_m, y=0.0, z=0.0),
                                  rotation=_yaw(yaw)))
    return FrameTransforms(transforms=out)


def _box(length_m: float, width_m: float, height_m: float, colour: Color) -> CubePrimitive:
    return CubePrimitive(pose=Pose(position=Vector3(x=length_m / 2, y=0.0, z=0.0),
                                   orientation=Quaternion(w=1.0)),
                         size=Vector3(x=length_m, y=width_m, z=height_m), color=colour)


def _line(points: Sequence[tuple[float, float]], colour: Color, width_m: float
          ) -> LinePrimitive:
    return LinePrimitive(pose=Pose(position=Vector3(), orientation=Quaternion(w=1.0)),
                         thickness=width_m, color=colour,
                         points=[Point3(x=x, y=y, z=0.0) for x, y in points])


def scene(vehicle: VehicleParams, namespace: str, stamp_ns: int, view: ViewState
          ) -> SceneUpdate:
    """The vehicle's entities: hull and tail (frame-locked to their links), waypoints with
    acceptance circles, the track. Each entity's id carries the vehicle's name, so an update
    replaces that vehicle's own entities only."""
    stamp = _stamp(stamp_ns)
    name = vehicle_name(namespace)
    a, b = vehicle.semi_axis_a_m, vehicle.semi_axis_b_m
    entities = [SceneEntity(
        timestamp=stamp, frame_id=frame(namespace, BASE_LINK), id=f'{name}/hull',
        frame_locked=True,
        spheres=[SpherePrimitive(pose=Pose(position=Vector3(), orientation=Quaternion(w=1.0)),
                                 size=Vector3(x=2 * a, y=2 * b, z=2 * b), color=HULL)])]
    for joint in chain(vehicle):
        box = (_box(vehicle.fin_chord_m, FIN_THICKNESS_M, vehicle.fin_span_m, FIN)
               if not joint.revolute else
               _box(vehicle.link_length_m, vehicle.joint_width_m, LINK_HEIGHT_M, TAIL))
        entities.append(SceneEntity(timestamp=stamp, frame_id=frame(namespace, joint.child),
                                    id=f'{name}/{joint.child}', frame_locked=True, cubes=[box]))
    mission = SceneEntity(
        timestamp=stamp, frame_id=WORLD_FRAME, id=f'{name}/waypoints',
        spheres=[SpherePrimitive(pose=Pose(position=Vector3(x=x, y=y, z=0.0),
                                           orientation=Quaternion(w=1.0)),
                                 size=Vector3(x=0.15, y=0.15, z=0.15), color=WAYPOINT)
                 for x, y in view.waypoints],
        lines=[_line(circle(x, y, view.acceptance_radius_m), WAYPOINT, 0.02)
               for x, y in view.waypoints[:CIRCLES_MAX]])
    track = SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id=f'{name}/track',
                        lines=[_line(list(view.track), TRACK, 0.03)] if len(view.track) > 1
                        else [])
    return SceneUpdate(entities=[*entities, mission, track])
