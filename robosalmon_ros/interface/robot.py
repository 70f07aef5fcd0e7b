"""The fish's robot description (URDF) and its tail joints, from the model (model.md §2, §3.4).

Links: ``base_link`` (the hull spheroid, FLU, origin at the centre of gravity), ``tail_link_1``
… ``tail_link_10`` (the spine links) and ``fin`` (the rigid caudal fin). Joints:
``tail_joint_1`` … ``tail_joint_10``, revolute about z; the fin is fixed to the last link.
Each tail link's frame is the D-H frame of model.md §3.4: origin at its joint, x along the link
towards the fin (aft), z up; ``tail_joint_1`` sits at x_root on the body axis with the frame
turned by pi about z (x aft, y starboard). A positive joint angle bends the tail to starboard,
the sign of ``tail/state``'s ``joint_angles_rad``.

Joint limits: the angle of each joint with the servo arm at its limit (``max_servo_angle_rad``
and the tendon bias), through the tendon map; the velocity limit: that joint's share of the
servo's no-load speed. ``urdf/robosalmon.urdf`` is :func:`urdf_text` of the default vehicle
(tools/generate_config.py; a test checks the shipped file); the plant and the hardware bridge
publish the text of the vehicle they run on ``robot_description``.
"""

import math
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.core.servo import ServoParams
from robosalmon_ros.core.tail import joint_angles_rad, tail_geometry

ROBOT_NAME = 'robosalmon'
BASE_LINK = 'base_link'
FIN_LINK = 'fin'
LINK_HEIGHT_M = 0.06  # drawing only: the spine links' height
FIN_THICKNESS_M = 0.004  # drawing only


def link_name(i: int) -> str:
    """The spine link after joint ``i`` (1-based, root first)."""
    return f'tail_link_{i}'


def joint_name(i: int) -> str:
    return f'tail_joint_{i}'


def joint_names(vehicle: VehicleParams) -> tuple[str, ...]:
    """The tail joints of the URDF, root first: the names of ``tail/joint_states``."""
    return tuple(joint_name(i) for i in range(1, vehicle.joint_count + 1))


@dataclass(frozen=True)
class ChainJoint:
    """One joint of the chain base_link -> tail links -> fin: the child's frame sits at
    ``x_m`` on the parent's x axis, turned by ``yaw_rad`` (plus the joint angle when
    ``revolute``) about z."""

    name: str
    parent: str
    child: str
    x_m: float
    yaw_rad: float
    revolute: bool


def chain(vehicle: VehicleParams) -> tuple[ChainJoint, ...]:
    """The URDF's joints, root first (the transforms of the live view follow the same)."""
    geom = tail_geometry(vehicle)
    joints = []
    parent = BASE_LINK
    for i in range(1, geom.joint_count + 1):
        x = geom.tail_root_x_m if i == 1 else geom.link_lengths_m[i - 2]
        joints.append(ChainJoint(joint_name(i), parent, link_name(i), x,
                                 math.pi if i == 1 else 0.0, True))
        parent = link_name(i)
    joints.append(ChainJoint('fin_joint', parent, FIN_LINK,
                             geom.link_lengths_m[geom.joint_count - 1], 0.0, False))
    return tuple(joints)


@dataclass(frozen=True)
class JointLimit:
    """One tail joint's limits: angle (rad, symmetric) and rate (rad/s)."""

    angle_rad: float
    rate_rad_s: float


def joint_limits(vehicle: VehicleParams, servo: ServoParams) -> tuple[JointLimit, ...]:
    """The limits of each tail joint, root first (see the module docstring)."""
    geom = tail_geometry(vehicle)
    beta = vehicle.max_servo_angle_rad + abs(vehicle.tendon_bias_rad)
    thetas, _ = joint_angles_rad(geom, beta)
    _, rates_near_zero = joint_angles_rad(geom, 1e-6)
    _, rates_at_limit = joint_angles_rad(geom, beta)
    speed = servo.no_load_speed_rad_s
    return tuple(JointLimit(abs(t), speed * max(a, b))
                 for t, a, b in zip(thetas, rates_near_zero, rates_at_limit, strict=True))


def _f(value: float) -> str:
    return f'{value:.6g}'


def _xyz(*values: float) -> str:
    return ' '.join(_f(v) for v in values)


def _inertial(mass_kg: float, ixx: float, iyy: float, izz: float, x_m: float = 0.0) -> str:
    return (f'    <inertial>\n      <origin xyz="{_xyz(x_m, 0, 0)}" rpy="0 0 0"/>\n'
            f'      <mass value="{_f(mass_kg)}"/>\n'
            f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" '
            f'izz="{_f(izz)}"/>\n    </inertial>\n')


def _box_link(name: str, length_m: float, width_m: float, height_m: float, mass_kg: float,
              colour: str) -> str:
    """A link drawn as a box from its frame's origin along +x."""
    ixx = mass_kg * (width_m**2 + height_m**2) / 12.0
    iyy = mass_kg * (length_m**2 + height_m**2) / 12.0
    izz = mass_kg * (length_m**2 + width_m**2) / 12.0
    geometry = (f'      <origin xyz="{_xyz(length_m / 2, 0, 0)}" rpy="0 0 0"/>\n'
                f'      <geometry><box size="{_xyz(length_m, width_m, height_m)}"/></geometry>\n')
    return (f'  <link name={quoteattr(name)}>\n'
            f'    <visual>\n{geometry}      <material name={quoteattr(colour)}/>\n'
            f'    </visual>\n'
            f'    <collision>\n{geometry}    </collision>\n'
            + _inertial(mass_kg, ixx, iyy, izz, length_m / 2) + '  </link>\n')


def urdf_text(vehicle: VehicleParams, servo: ServoParams) -> str:
    """The URDF of the fish (see the module docstring)."""
    geom = tail_geometry(vehicle)
    a, b = vehicle.semi_axis_a_m, vehicle.semi_axis_b_m
    tail_mass = vehicle.tail_mass_kg
    link_mass = tail_mass * 0.8 / geom.joint_count  # the fin takes the rest
    hull_mass = vehicle.mass_kg - tail_mass
    # the hull: URDF has no ellipsoid; a cylinder of the spheroid's length and radius (as
    # model.md's cross-flow strips); the live view draws the spheroid itself
    hull = (f'  <link name="{BASE_LINK}">\n'
            '    <visual>\n'
            '      <origin xyz="0 0 0" rpy="0 1.5707963 0"/>\n'
            f'      <geometry><cylinder radius="{_f(b)}" length="{_f(2 * a)}"/></geometry>\n'
            '      <material name="hull"/>\n'
            '    </visual>\n'
            + _inertial(hull_mass, 0.4 * hull_mass * b * b,
                        0.2 * hull_mass * (a * a + b * b), 0.2 * hull_mass * (a * a + b * b))
            + '  </link>\n')
    parts = [
        '<?xml version="1.0"?>\n',
        '<!-- RoboSalmon: hull, 10 tendon-driven tail joints and the caudal fin (model.md §2, '
        '§3.4). GENERATED by tools/generate_config.py from the model '
        '(robosalmon_ros/interface/robot.py); do not edit. -->\n',
        f'<robot name="{ROBOT_NAME}">\n',
        '  <material name="hull"><color rgba="0.55 0.6 0.65 1"/></material>\n',
        '  <material name="tail"><color rgba="0.8 0.45 0.3 1"/></material>\n',
        '  <material name="fin"><color rgba="0.85 0.3 0.25 1"/></material>\n',
        hull,
    ]
    limits = joint_limits(vehicle, servo)
    effort = servo.stall_torque_n_m
    for i, joint in enumerate(chain(vehicle)):
        origin = (f'<origin xyz="{_xyz(joint.x_m, 0, 0)}" rpy="0 0 {_f(joint.yaw_rad)}"/>')
        if joint.revolute:
            parts.append(_box_link(joint.child, geom.link_lengths_m[i], vehicle.joint_width_m,
                                   LINK_HEIGHT_M, link_mass, 'tail'))
            parts.append(
                f'  <joint name="{joint.name}" type="revolute">\n'
                f'    <parent link="{joint.parent}"/>\n    <child link="{joint.child}"/>\n'
                f'    {origin}\n    <axis xyz="0 0 1"/>\n'
                f'    <limit lower="{_f(-limits[i].angle_rad)}" upper="{_f(limits[i].angle_rad)}" '
                f'effort="{_f(effort)}" velocity="{_f(limits[i].rate_rad_s)}"/>\n'
                '  </joint>\n')
        else:
            parts.append(_box_link(joint.child, vehicle.fin_chord_m, FIN_THICKNESS_M,
                                   vehicle.fin_span_m, tail_mass - link_mass * geom.joint_count,
                                   'fin'))
            parts.append(
                f'  <joint name="{joint.name}" type="fixed">\n'
                f'    <parent link="{joint.parent}"/>\n    <child link="{joint.child}"/>\n'
                f'    {origin}\n  </joint>\n')
    parts.append('</robot>\n')
    return ''.join(parts)
