"""hardware_bridge: the tail servo through the Pololu Micro Serial Servo Controller, the shaft
pot (and a heading sensor) through the PIC 18F2480 (hardware.md).

``tail/servo_setpoint`` (JointState, joint ``tail_servo``) goes out as a set-absolute-position
packet clamped to the calibrated pulse limits. PIC telemetry (RSP/1) becomes
``tail/servo_measured`` (angle and rate) and, from HEADING frames, ``imu/data``. Board presence
is telemetry within ``presence_timeout_ms``: absent at start, the node says so and keeps trying
(the ports reopen with a back-off); lost mid-run, an ERROR at once and a neutral command if the
Pololu port still takes writes; back, the start-up packets again. No setpoint for ``watchdog_ms``
(wall time): neutral once, then hold. ``hardware/enable`` (std_srvs/SetBool) switches the servo
on or limp, the operator's stop. Bad input (a setpoint that is not finite or beyond the limits,
garbage on the telemetry line, a pot glitch or a reading beyond the servo's travel, a PIC clock
jump, reset or error report) is a WARN naming it, which clears WARN_HOLD_NS after the last one
(board/bridge.py); published angles stay inside the servo's travel, rates within the glitch
bound, stamps never go backwards. ``mode``: ``hardware`` and ``hil`` drive the board (in ``hil``
the plant simulator swims with ``tail/servo_measured``); ``absent`` opens no port and only
reports. Serial I/O runs in its own threads (hardware/serial_port.py); telemetry is parsed and
published in the reader thread as it arrives; callbacks never block on a port.
"""

import math
import threading
import time
from pathlib import Path
from typing import Any

from sensor_msgs.msg import Imu
from std_srvs.srv import SetBool

from robosalmon_ros.board.bridge import BridgeConfig, BridgeCore, BridgeError
from robosalmon_ros.board.pic_telemetry import TelemetryParser
from robosalmon_ros.core import frames, warmup
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.core.servo import ServoParams
from robosalmon_ros.core.tail import joint_angles_rad, tail_geometry
from robosalmon_ros.hardware.serial_port import SerialPort
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics
from robosalmon_ros.interface.config import load_calibration
from robosalmon_ros.interface.robot import joint_names, urdf_text
from robosalmon_ros.runtime.diagnostics import Diagnostics
from robosalmon_ros.runtime.endpoints import advertise, subscribe
from robosalmon_ros.runtime.lifecycle import ClosingNode, run_node
from robosalmon_ros.runtime.parameters import ParamTable, StartupError
from robosalmon_ros.runtime.ticks import steady_clock
from robosalmon_ros.runtime.view import VehicleView

SENSOR_FRAME = 'base_link'
# RSP/1 frames read on the Pololu port that say the ports were given swapped
SWAPPED_FRAMES = 3
# bytes on the PIC port without one good frame that say it is no PIC (the telemetry is about
# 1 kB/s)
NOT_TELEMETRY_BYTES = 512
UNKNOWN_VARIANCE = 1e6  # rad^2: roll and pitch are not measured


class HardwareBridge(ClosingNode):
    """Setpoints to the Pololu board, PIC telemetry to measurements, presence and safety."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('hardware_bridge', **kwargs)
        self.lock = threading.Lock()
        self.pololu: SerialPort | None = None  # destroy_node may come before they exist
        self.pic: SerialPort | None = None
        self.table = ParamTable(self, 'hardware_bridge', on_change=self.on_params)
        p = self.table.values()
        self.mode = p['mode']
        try:
            cal = load_calibration(Path(p['calibration_file']) if p['calibration_file'] else None)
            config = BridgeConfig(p['servo_channel'], p['watchdog_ms'], p['presence_timeout_ms'])
        except (RoboSalmonError, FileNotFoundError) as exc:
            raise StartupError(str(exc)) from None
        self.core = BridgeCore(cal, config)
        self.parser = TelemetryParser()
        # what comes back on the Pololu port (the controller sends nothing): RSP/1 frames there
        # are the PIC's, so the two ports were given swapped
        self.pololu_parser = TelemetryParser()
        self.diag = Diagnostics(self, hardware_id='robosalmon_board')
        self.pololu_generation = 0
        self.neutral_sent = False
        self.last_poll_ns: int | None = None  # (the watchdog: was this process away?)
        self.last_latency_ms = math.nan
        self.line_errors = 0  # the parser's error counters when last checked
        self.reported_kinds: frozenset[str] = frozenset()  # the passing warnings last reported
        self.last_stamp_ns = {'servo': 0, 'imu': 0}  # per topic: stamps never go back
        self.measured_pub = advertise(self, topics.SERVO_MEASURED)
        self.imu_pub = advertise(self, topics.IMU)
        subscribe(self, topics.SERVO_SETPOINT, self.on_setpoint,
                                 raw=True)
        self.create_service(SetBool, topics.HARDWARE_ENABLE.name, self.on_enable)
        # on the vehicle this node shows the tail to RViz; in HIL the plant does
        self.view: VehicleView | None = None
        if self.mode == 'hardware':
            self.vehicle = VehicleParams()
            self.tail = tail_geometry(self.vehicle)
            self.view = VehicleView(self, urdf_text(self.vehicle, ServoParams()),
                                    joint_names(self.vehicle), p['acceptance_radius_m'],
                                    lockstep=False)
        if self.mode == 'absent':
            self.diag.set(1, 'mode absent: no board is driven', board_present=False)
            # no port to poll; only the passing warnings (a bad setpoint) have to clear
            self.create_timer(0.1, self.refresh, clock=steady_clock())
            return
        self.pololu = SerialPort(p['pololu_port'], p['pololu_baud'])
        # telemetry is handled in the reader thread as it arrives (this rclpy's events executor
        # has no guard conditions to wake it); the lock keeps the core to one thread at a time
        self.pic = SerialPort(p['pic_port'], p['pic_baud'], on_data=self.on_telemetry)
        # said before the reader thread can report the board present
        self.report(1, f'board absent: no telemetry yet on {p["pic_port"]}')
        self.pololu.start()
        self.pic.start()
        self.create_timer(p['poll_period_ms'] / 1000.0, self.poll, clock=steady_clock())

    def on_params(self, changed: dict[str, Any]) -> str | None:
        values = {**self.table.values(), **changed}
        try:
            config = BridgeConfig(values['servo_channel'], values['watchdog_ms'],
                                  values['presence_timeout_ms'])
            with self.lock:
                self.core.config = config
        except BridgeError as exc:
            return str(exc)
        return None

    def report(self, level: int, message: str) -> None:
        self.diag.set(level, message, **self.counters())

    def counters(self) -> dict[str, object]:
        """The status's keys: presence, the parser's counters, the ports, the last latency."""
        parser, core, pic, pololu = self.parser, self.core, self.pic, self.pololu
        return {
            'board_present': core.present, 'mode': self.mode, 'enabled': core.enabled,
            'frames': parser.frames, 'drops': parser.drops, 'crc_errors': parser.bad_crc,
            'rejected': parser.rejected, 'bad_headers': parser.bad_header,
            'skipped_bytes': parser.skipped_bytes, 'resets': parser.resets,
            'last_latency_ms': self.last_latency_ms, 'clamped_setpoints': core.clamped,
            'last_pulse_us': math.nan if core.last_pulse_us is None else core.last_pulse_us,
            'pololu_connected': bool(pololu and pololu.status.connected),
            'pic_connected': bool(pic and pic.status.connected),
            'reader_errors': pic.status.callback_errors if pic else 0,
            'port_error': (pic.status.last_error if pic else '') or (
                pololu.status.last_error if pololu else ''),
        }

    # ---- setpoints and the operator -------------------------------------------------------------
    def on_setpoint(self, data: bytes) -> None:
        with self.lock:
            # the setpoint's time is when it is applied, not when the callback began: one that
            # waited for the lock past the watchdog would be sent, then centred at once
            now = time.monotonic_ns()
            try:
                decoded = m.setpoint_from_bytes(data)
            except RoboSalmonError as exc:
                self.core.warn('setpoint', f'ignored {topics.SERVO_SETPOINT.name}: {exc}', now)
                self.update_status()
                return
            try:
                packet = self.core.on_setpoint(decoded[1], now)
            except RoboSalmonError:  # the core raised its warning
                packet = None
            self.update_status()
        if packet is not None and self.pololu is not None:
            self.pololu.send(packet)

    def on_enable(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        with self.lock:
            packets = self.core.set_enabled(bool(request.data))
        sent = self.pololu is not None and self.pololu.send(packets)
        state = 'on' if request.data else 'limp (servo off)'
        response.success = bool(sent)
        response.message = f'servo {state}' + ('' if sent else ': the Pololu port is not open')
        self.get_logger().warning(f'hardware/enable: {response.message}')
        with self.lock:
            self.update_status()
        return response

    # ---- telemetry, presence, watchdog ----------------------------------------------------------
    def on_telemetry(self) -> None:
        with self.lock:
            self.handle_telemetry()

    def handle_telemetry(self) -> None:
        assert self.pic is not None and self.pololu is not None
        was_present = self.core.present
        seen_before = self.core.last_frame_ns is not None
        for received_ns, chunk in self.pic.drain():
            synced = self.parser.frames > 0
            frames = self.parser.feed(chunk)
            self.check_line(synced, received_ns)
            if not frames:
                continue
            servo, heading = self.core.on_frames(frames, received_ns)
            ros_now = self.get_clock().now().nanoseconds
            steady_now = time.monotonic_ns()
            for s in servo:
                stamp = self.ros_stamp('servo', ros_now - (steady_now - s.stamp_ns))
                self.measured_pub.publish(m.joint_state_bytes(s.angle_rad, s.rate_rad_s, stamp))
                if self.view is not None:  # no position on the vehicle: no track
                    joints, _ = joint_angles_rad(self.tail, s.angle_rad)
                    self.view.update(stamp, math.nan, math.nan, tuple(joints))
            for h in heading:
                stamp = self.ros_stamp('imu', ros_now - (steady_now - h.stamp_ns))
                self.imu_pub.publish(imu_message(h.yaw_rad, h.yaw_rate_rad_s, stamp))
            self.last_latency_ms = (time.monotonic_ns() - received_ns) / 1e6
        self.core.pic_errors.clear()  # the core raised their warnings
        if self.core.present and not was_present and seen_before:
            # back after a loss (a power cycle forgets the servo's state): start again
            self.pololu.send(self.core.start_packets())
        self.update_status()

    def ros_stamp(self, topic: str, stamp_ns: int) -> int:
        """A steady-clock stamp moved to the ROS clock, never before the topic's last one (the
        two clocks are read a moment apart, and the ROS clock may be stepped)."""
        stamp_ns = max(stamp_ns, self.last_stamp_ns[topic])
        self.last_stamp_ns[topic] = stamp_ns
        return stamp_ns

    def check_line(self, synced: bool, now_ns: int) -> None:
        """A WARN when, once in sync (a mid-stream connect skips a partial frame first), the
        line carries anything but good frames: CRC or header errors, rejected frames, skipped
        bytes."""
        parser = self.parser
        errors = parser.bad_crc + parser.bad_header + parser.rejected + parser.skipped_bytes
        if synced and errors > self.line_errors:
            self.core.warn('line', f'garbage on the telemetry line ({parser.bad_crc} bad CRC, '
                           f'{parser.bad_header} bad headers, {parser.rejected} rejected, '
                           f'{parser.skipped_bytes} bytes skipped so far)', now_ns)
        self.line_errors = errors

    def poll(self) -> None:
        """The time-driven part: a reconnected Pololu port, a silent board, the watchdog (and
        telemetry a wake-up missed)."""
        with self.lock:
            self.check_timeouts()

    def refresh(self) -> None:
        with self.lock:
            self.update_status()

    def check_timeouts(self) -> None:
        assert self.pic is not None and self.pololu is not None
        now = time.monotonic_ns()
        if self.pololu.status.generation != self.pololu_generation:
            # (re)connected: servo on and neutral before any setpoint
            self.pololu_generation = self.pololu.status.generation
            self.pololu.send(self.core.start_packets())
        self.handle_telemetry()
        for _, chunk in self.pololu.drain():  # (an echoing line must not pile up either)
            if self.pololu_parser.frames < SWAPPED_FRAMES:
                self.pololu_parser.feed(chunk)
        if self.core.lost(now, input_pending=self.pic.waiting() > 0):
            # centre the tail if the port still takes writes (not while the operator has it limp)
            self.neutral_sent = self.core.enabled and self.pololu.send(self.core.neutral_packet())
        away_ns = 0 if self.last_poll_ns is None else now - self.last_poll_ns
        self.last_poll_ns = now
        packet = self.core.watchdog(now, away_ns)
        if packet is not None:
            self.pololu.send(packet)
        self.update_status()
        self.diag.update(**self.counters())

    def status_now(self) -> tuple[int, str]:
        """The level and message the bridge's state calls for (checked every poll, so a
        passing warning, such as an ignored setpoint, clears WARN_HOLD_NS after its cause is
        gone). An ERROR wins over every WARN; the WARNs are all named."""
        core = self.core
        warnings = core.warnings(time.monotonic_ns())
        if self.pololu is None:  # mode absent
            return 1, '; '.join(['mode absent: no board is driven', *warnings])
        if not core.present and core.last_frame_ns is not None:  # seen, then silent
            tail = '; neutral sent' if self.neutral_sent else (
                '; the servo is limp' if not core.enabled else '; the Pololu port is gone too')
            return 2, (f'board lost: no telemetry for {core.config.presence_timeout_ms:.0f} ms'
                       + tail)
        if not core.present:
            return 1, 'board absent: ' + self.why_absent()
        if not self.pololu.status.connected:
            return 2, f'the Pololu port is gone: {self.pololu.status.last_error}'
        parts = []
        if not core.enabled:
            parts.append('servo limp (hardware/enable false)')
        elif core.watchdog_fired:
            parts.append(f'no tail/servo_setpoint for {core.config.watchdog_ms:.0f} ms: '
                         'neutral, holding')
        parts += warnings
        return (1, '; '.join(parts)) if parts else (0, 'board present')

    def why_absent(self) -> str:
        """What the ports say while no telemetry has come: a port that cannot be opened (not
        there yet, or never), bytes on the PIC port that are no telemetry, the PIC's frames
        on the Pololu port (the two given swapped)."""
        assert self.pic is not None and self.pololu is not None
        pic_port, pololu_port = self.table.value('pic_port'), self.table.value('pololu_port')
        parts = []
        if self.pololu_parser.frames >= SWAPPED_FRAMES:
            parts.append(f"{pololu_port} (--pololu-port) sends the PIC's telemetry: are "
                         '--pololu-port and --pic-port swapped?')
        if not self.pic.status.connected:
            parts.append(f'the PIC port: {self.pic.status.last_error or "not open yet"}; '
                         'trying again')
        elif self.pic.status.bytes_in > NOT_TELEMETRY_BYTES and self.parser.frames == 0:
            parts.append(f'{pic_port} (--pic-port) sends bytes that are no PIC telemetry '
                         '(RSP/1)')
        else:
            parts.append(f'no telemetry yet on {pic_port}')
        if not self.pololu.status.connected:
            parts.append(f'the Pololu port: {self.pololu.status.last_error or "not open yet"}')
        return '; '.join(parts)

    def update_status(self) -> None:
        if self._closed:  # released: the ports were stopped on purpose, nothing was lost
            return
        level, message = self.status_now()
        kinds = self.core.warning_kinds
        if (self.diag.level, self.diag.message) != (bytes([level]), message):
            was = self.diag.level
            self.report(level, message)
            if kinds - self.reported_kinds and was == self.diag.level:
                # a new kind of bad input while already warning: said at once, not at the
                # next 1 Hz report (a new glitch of a known kind waits for it)
                self.diag.publish()
        self.reported_kinds = kinds

    def release(self) -> None:
        if self.pololu is not None:
            if self.pololu.status.connected and self.core.enabled:
                self.pololu.send(self.core.neutral_packet())  # leave the tail centred
                time.sleep(0.05)
            self.pololu.stop()
        if self.pic is not None:
            self.pic.stop()


def imu_message(yaw_ned_rad: float, yaw_rate_ned_rad_s: float, stamp_ns: int) -> Imu:
    """imu/data from a heading: ENU orientation from the yaw alone (roll and pitch unknown, a
    huge variance), FLU yaw rate, no acceleration (covariance -1: not provided)."""
    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = SENSOR_FRAME
    q = frames.ned_euler_to_enu_quaternion(0.0, 0.0, yaw_ned_rad)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
    msg.orientation_covariance[0] = msg.orientation_covariance[4] = UNKNOWN_VARIANCE
    msg.orientation_covariance[8] = math.radians(1.0) ** 2
    msg.angular_velocity.z = -yaw_rate_ned_rad_s
    msg.angular_velocity_covariance[0] = msg.angular_velocity_covariance[4] = UNKNOWN_VARIANCE
    msg.angular_velocity_covariance[8] = math.radians(0.5) ** 2
    msg.linear_acceleration_covariance[0] = -1.0
    return msg


def main(args: list[str] | None = None) -> int:
    return run_node(HardwareBridge, args, kernels=(warmup.FRAMES,))


if __name__ == '__main__':
    raise SystemExit(main())
