"""trajectory.csv columns (core/runner.py COLUMNS) from the graph's serialized messages.

One function per message: it returns the header stamp (ns) and the columns the message gives,
in the core's conventions (NED, FRD; the tail's positions and forces starboard positive, so the
sign of FLU y flips). ``robosalmon mission`` builds its rows from them and ``robosalmon report``
its table. The mission then applies what only it knows (the tail offset after the driver's
limits; no reference or cross-track error without a controller or a mission), so the two agree
column for column on a closed-loop mission. Every function raises WireError on malformed bytes
or wrong frame ids.
"""

from robosalmon_ros.core import frames
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import wire

Columns = dict[str, float]


def odom_columns(data: bytes) -> tuple[int, Columns]:
    stamp, meas = m.measurement_from_bytes(data)
    return stamp, {
        'north_m': meas.north_m, 'east_m': meas.east_m, 'down_m': meas.down_m,
        'roll_rad': meas.roll_rad, 'pitch_rad': meas.pitch_rad, 'yaw_rad': meas.yaw_rad,
        'u_m_s': meas.u_m_s, 'v_m_s': meas.v_m_s, 'w_m_s': meas.w_m_s,
        'p_rad_s': meas.p_rad_s, 'q_rad_s': meas.q_rad_s, 'r_rad_s': meas.r_rad_s,
    }


def tail_state_columns(data: bytes) -> tuple[int, Columns]:
    msg = wire.decode_tail_state(data)
    s = m.tail_state_reading(msg)
    return msg.stamp_ns, {
        'servo_cmd_rad': s.servo_setpoint_rad, 'servo_rad': s.servo_angle_rad,
        'servo_current_a': s.servo_current_a, 'fin_tip_y_m': -s.fin_tip_y_m,
        'fin_angle_rad': -s.fin_angle_rad, 'thrust_n': s.thrust_n,
        'servo_rate_rad_s': s.servo_rate_rad_s, 'servo_voltage_v': s.servo_voltage_v,
        'lateral_force_n': -s.lateral_force_n, 'yaw_moment_n_m': -s.yaw_moment_n_m,
        'servo_energy_j': s.servo_energy_j,
    }


def tail_command_columns(data: bytes) -> tuple[int, Columns]:
    """The commanded offset, and the gait (``frequency_hz``, ``amplitude_rad``: not in the CSV)."""
    msg = wire.decode_tail_command(data)
    frequency_hz, amplitude_rad, offset_rad = msg.values
    return msg.stamp_ns, {'tail_offset_rad': offset_rad, 'frequency_hz': frequency_hz,
                          'amplitude_rad': amplitude_rad}


def heading_reference_columns(data: bytes) -> tuple[int, Columns]:
    msg = wire.decode_heading_reference(data)
    if msg.frame_id != m.WORLD_FRAME:
        raise wire.WireError(f'heading reference in frame {msg.frame_id!r}, not '
                             f'{m.WORLD_FRAME!r}')
    return msg.stamp_ns, {'yaw_ref_rad': frames.enu_yaw_to_ned_yaw(msg.values[0])}


def guidance_status_columns(data: bytes) -> tuple[int, Columns]:
    """Cross-track error and active waypoint, and the mission ``state`` (not a CSV column)."""
    status = wire.decode_guidance_status(data)
    return status.stamp_ns, {'cross_track_m': status.cross_track_m,
                             'waypoint_index': float(status.active_index),
                             'state': float(status.state),
                             'waypoint_count': float(status.waypoint_count)}


def current_columns(data: bytes) -> tuple[int, Columns]:
    msg = wire.decode_twist_stamped(data)
    current = m.current_from_twist(msg)
    return msg.stamp_ns, {'current_north_m_s': float(current[0]),
                          'current_east_m_s': float(current[1]),
                          'current_down_m_s': float(current[2])}


def servo_joint_columns(data: bytes, angle: str, rate: str) -> tuple[int, Columns]:
    """A ``tail_servo`` JointState (setpoint or measured) as the ``angle`` and ``rate`` columns."""
    msg = wire.decode_joint_state(data)
    position, velocity = m.servo_from_joint_state(msg)
    return msg.stamp_ns, {angle: position, rate: velocity}


def imu_columns(data: bytes) -> tuple[int, Columns]:
    """imu/data (the hardware bridge's heading): attitude and body rates."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu

    try:
        msg = deserialize_message(data, Imu)
    except Exception as exc:  # rclpy raises its C layer's errors unwrapped
        raise wire.WireError(f'Imu: {exc}') from None
    stamp, (roll, pitch, yaw), (p, q, r) = m.imu_attitude(msg)
    return stamp, {'roll_rad': roll, 'pitch_rad': pitch, 'yaw_rad': yaw, 'p_rad_s': p,
                   'q_rad_s': q, 'r_rad_s': r}
