"""heading_controller: PID or sliding-mode steering from ``odom`` and the heading reference.

Lock-step: computes tick k once ``odom`` (k) and ``guidance/heading_reference`` (k) have both
arrived (only ``odom`` with ``controller: none``) and publishes ``tail/command`` (k) with the
gait's frequency and amplitude and the offset. ``controller`` and every gain can be changed at
run time; the change takes effect at the next tick and the switch is bumpless. Bad input (NaN in
odom or the reference) holds the last offset and is reported on /diagnostics. On the vehicle
(``heading_source: imu``, real time) the heading comes from ``imu/data`` instead of ``odom``,
one step per tick, holding the first heading seen until a reference arrives. In real time no
heading measurement for ``input_timeout_s`` (a link to the shore that was cut, a sensor that
stopped) commands the tail to neutral (offset 0, and no beat: a fish that cannot steer stops
rather than swim straight on) at the tick rate, with an ERROR, until the heading comes back.
"""

import math
import time
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Imu

from robosalmon_msgs.msg import ControllerState as ControllerStateMsg
from robosalmon_ros.core import frames, warmup
from robosalmon_ros.core.control import (
    ControllerConfig,
    ControllerState,
    IsmcGains,
    PidGains,
    design_smc,
    heading_control_step,
)
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.scenario import MAX_TICKS, steering_model
from robosalmon_ros.core.schedule import schedule_value
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.config import load_identified
from robosalmon_ros.interface.parameters import scenario_section
from robosalmon_ros.runtime.diagnostics import Diagnostics
from robosalmon_ros.runtime.endpoints import advertise, subscribe
from robosalmon_ros.runtime.lifecycle import run_node
from robosalmon_ros.runtime.outbox import Outbox, TickAnswers
from robosalmon_ros.runtime.parameters import ParamTable, StartupError
from robosalmon_ros.runtime.ticks import RunTime, ns_stamp, steady_clock, tick_ns, tick_of

# inputs waiting for their tick's other half, at most (a replay's odom may lead its references)
HELD_MAX = 100_000


class HeadingController(Node):
    """Heading control on the tail offset (model.md §5)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('heading_controller', **kwargs)
        self.table = ParamTable(self, 'heading_controller', on_change=self.on_params)
        try:
            values = self.table.values()
            self.identified = steering_model(
                scenario_section('heading_controller', values, 'controller.steering'),
                load_identified())
            self.config = self.make_config(values)
        except RoboSalmonError as exc:
            raise StartupError(str(exc)) from None
        self.pending: ControllerConfig | None = None
        self.gait = self.read_gait(self.table.values())
        self.schedule = self.read_schedule(self.table.values())
        self.dt = 1.0 / self.table.value('tick_hz')
        self.tick_len_ns = tick_ns(self.table.value('tick_hz'))
        self.lockstep = bool(self.table.value('lockstep'))
        self.run_time = RunTime(self.lockstep)
        self.state = ControllerState()
        self.odoms: dict[int, tuple[int, m.Measurement | None]] = {}  # None: refused
        self.refs: dict[int, wire.Stamped] = {}
        self.latest_ref: wire.Stamped | None = None
        self.last_offset = 0.0
        self.pub = advertise(self, topics.TAIL_COMMAND)
        self.answers = TickAnswers()  # its outbox comes with the diagnostics
        self.state_pub = advertise(self, topics.CONTROLLER_STATE)
        self.heading_source = self.table.value('heading_source')
        if self.heading_source == 'imu' and self.lockstep:
            raise StartupError('heading_source imu needs lockstep false (imu/data is not ticked)')
        self.last_imu_ns: int | None = None
        self.hold_ref: wire.Stamped | None = None
        # the tick's messages travel serialized (see interface/wire.py)
        if self.heading_source == 'odom':
            subscribe(self, topics.ODOM, self.on_odom, raw=True)
        else:
            subscribe(self, topics.IMU, self.on_imu)
        subscribe(self, topics.HEADING_REFERENCE, self.on_reference, raw=True)
        self.diag = Diagnostics(self)
        self.answers.outbox = Outbox(self, self.diag, self.lockstep)
        source = topics.ODOM.name if self.heading_source == 'odom' else topics.IMU.name
        self.source = source
        self.diag.set(0, f'waiting for {source}', controller=self.config.controller)
        self.input_timeout_s = float(self.table.value('input_timeout_s'))
        self.last_input_wall: float | None = None
        self.input_lost = False
        if not self.lockstep:
            self.create_timer(self.dt, self.check_input, clock=steady_clock())

    # ---- parameters -----------------------------------------------------------------------------
    def make_config(self, p: dict[str, Any]) -> ControllerConfig:
        ident = self.identified
        poles = tuple(p['smc.poles'])
        if len(poles) != 2:
            raise RoboSalmonError('smc.poles needs two values')
        return ControllerConfig(
            controller=p['controller'],
            pid=PidGains(kp=p['pid.kp'], ki=p['pid.ki'], kd=p['pid.kd']),
            smc=design_smc(np.array(ident.a_matrix), np.array(ident.b_vector),
                           (poles[0], poles[1]), p['smc.eta'], p['smc.phi']),
            ismc=IsmcGains(nomoto_k=ident.nomoto_k, nomoto_t=ident.nomoto_t,
                           lam=p['ismc.lambda'], k_d=p['ismc.k_d'], k_sigma=p['ismc.k_sigma'],
                           phi_b=p['ismc.phi_b']),
            max_offset_rad=math.radians(p['max_offset_deg']),
            filter_tau_s=p['filter_tau_s'],
            transfer_tau_s=p['transfer_tau_s'],
        )

    @staticmethod
    def read_gait(p: dict[str, Any]) -> tuple[float, float]:
        return p['gait.frequency_hz'], math.radians(p['gait.amplitude_deg'])

    @staticmethod
    def read_schedule(p: dict[str, Any]) -> tuple[tuple[float, float], ...]:
        times, offsets = list(p['offset_schedule.t_s']), list(p['offset_schedule.offset_deg'])
        if len(times) != len(offsets):
            raise RoboSalmonError('offset_schedule.t_s and offset_deg differ in length')
        if times != sorted(times):
            raise RoboSalmonError('offset_schedule.t_s must be increasing')
        return tuple((t, math.radians(o)) for t, o in zip(times, offsets, strict=True))

    def on_params(self, changed: dict[str, Any]) -> str | None:
        values = {**self.table.values(), **changed}
        try:
            config = self.make_config(values)
            schedule = self.read_schedule(values)
        except RoboSalmonError as exc:
            return str(exc)
        # applied at the next tick boundary
        self.pending = config
        self.gait = self.read_gait(values)
        self.schedule = schedule
        return None

    # ---- inputs ---------------------------------------------------------------------------------
    def on_odom(self, data: bytes) -> None:
        decoded = self.diag.decoded(m.odom_from_bytes, data, topics.ODOM.name)
        if decoded is None:
            return
        stamp, meas, problem = decoded
        if problem is not None:  # the tick is still answered, with the last offset
            self.diag.ignored(f'ignored odom: {problem}; holding the last offset')
        odom = (stamp, None if problem else meas)
        if not self.lockstep:
            self.compute(odom, self.latest_ref)
            return
        if self.answers.repeat(odom[0]):
            return
        k = tick_of(odom[0], self.tick_len_ns)
        if self.too_far_ahead(k, self.odoms):
            return
        self.odoms[k] = odom
        self.try_compute(k)

    def on_imu(self, msg: Imu) -> None:
        """Heading from the vehicle's sensor: one control step per tick (the sensor may run
        faster). Without a heading reference the controller holds the first heading it saw."""
        try:
            stamp, meas = measurement_from_imu(msg)
        except RoboSalmonError as exc:
            self.diag.ignored(f'ignored imu/data: {exc}')
            return
        if self.last_imu_ns is not None and stamp - self.last_imu_ns < 0.9 * self.tick_len_ns:
            return
        self.last_imu_ns = stamp
        if self.hold_ref is None:
            self.hold_ref = wire.Stamped(stamp, m.WORLD_FRAME, (
                frames.ned_yaw_to_enu_yaw(meas.yaw_rad), 0.0))
            self.get_logger().info(
                f'heading hold at {math.degrees(meas.yaw_rad):.1f} deg until a reference comes')
        self.compute((stamp, meas), self.latest_ref or self.hold_ref)

    def on_reference(self, data: bytes) -> None:
        msg = self.diag.decoded(wire.decode_heading_reference, data, 'the heading reference')
        if msg is None:
            return
        if not all(math.isfinite(v) for v in msg.values):  # said now; its tick holds the offset
            self.diag.ignored('ignored a heading reference that is not finite; holding the last '
                              'offset')
        self.latest_ref = msg
        if self.lockstep and not self.answers.answered(msg.stamp_ns):
            k = tick_of(msg.stamp_ns, self.tick_len_ns)
            if self.too_far_ahead(k, self.refs):
                return
            self.refs[k] = msg
            self.try_compute(k)

    def too_far_ahead(self, k: int, held: dict[int, Any]) -> bool:
        """An input no run reaches (a garbage stamp: more than MAX_TICKS beyond the last tick
        answered) is ignored, since it would be held for ever. In a replay the odom stream may
        run far ahead of the references (a slow guidance), so the distance alone is no test;
        beyond HELD_MAX inputs waiting, the furthest ahead goes."""
        last = 0 if self.answers.stamp_ns is None else tick_of(self.answers.stamp_ns,
                                                               self.tick_len_ns)
        if k - last > MAX_TICKS:
            self.diag.ignored(f'ignored an input of tick {k}: {k - last} ticks ahead of tick '
                              f'{last}, beyond any run')
            return True
        if len(held) >= HELD_MAX:
            dropped = max(held)
            del held[dropped]
            self.diag.ignored(f'ignored an input of tick {dropped}: {HELD_MAX} are waiting')
        return False

    def try_compute(self, k: int) -> None:
        if k not in self.odoms:
            return
        needs_ref = self.config.controller != 'none' or (
            self.pending is not None and self.pending.controller != 'none')
        if needs_ref and k not in self.refs:
            return
        odom = self.odoms.pop(k)
        ref = self.refs.pop(k, None)
        for old in [j for j in self.odoms if j < k]:
            del self.odoms[old]
        for old in [j for j in self.refs if j < k]:
            del self.refs[old]
        self.compute(odom, ref)

    def check_input(self) -> None:
        """Real time, each tick: no heading for input_timeout_s commands neutral (offset 0,
        no beat)."""
        last = self.last_input_wall
        if last is None or time.monotonic() - last <= self.input_timeout_s:
            return
        if not self.input_lost:
            self.input_lost = True
            self.diag.set(2, f'no {self.source} for {self.input_timeout_s:g} s: commanding '
                             'offset 0 and no beat until it comes back')
        self.last_offset = 0.0
        stamp = self.get_clock().now().nanoseconds
        self.answers.send(stamp, self.pub, wire.encode_tail_command(stamp, 0.0, 0.0, 0.0))

    # ---- the step -------------------------------------------------------------------------------
    def compute(self, odom: tuple[int, m.Measurement | None], ref: wire.Stamped | None
                ) -> None:
        """The tail command answering ``odom`` (stamp ns, measurement; None: refused, the last
        offset is held)."""
        if self.pending is not None:
            self.config, self.pending = self.pending, None
            self.diag.update(controller=self.config.controller)
        odom_stamp, meas = odom
        if not self.lockstep:
            self.last_input_wall = time.monotonic()
            if self.input_lost:
                self.input_lost = False
                self.diag.set(0, 'running')
        t_s = self.run_time.seconds(odom_stamp)
        cfg = self.config
        offset = self.last_offset
        out = None
        if cfg.controller == 'none':
            offset = schedule_value(self.schedule, t_s, 0.0)
        elif meas is None:
            pass  # refused odom (said in on_odom): the last offset
        elif ref is None:
            self.diag.set(1, 'no heading reference yet; holding the last offset')
        else:
            yaw_ref = frames.enu_yaw_to_ned_yaw(ref.values[0])
            try:
                self.state, out = heading_control_step(
                    cfg, self.state, meas.yaw_rad, meas.r_rad_s, yaw_ref,
                    -ref.values[1], self.dt)
                offset = out.offset_rad
                if self.diag.message != 'running':
                    self.diag.set(0, 'running')
            except RoboSalmonError as exc:
                self.diag.ignored(f'ignored an input ({exc}); holding the last offset')
        self.last_offset = offset
        frequency, amplitude = self.gait
        # stamped with the odom it answers, in real time too (the latency is measurable)
        self.answers.send(odom_stamp, self.pub,
                          wire.encode_tail_command(odom_stamp, frequency, amplitude, offset))
        if self.state_pub.get_subscription_count() == 0:
            return
        state = ControllerStateMsg(controller=cfg.controller, offset_rad=offset)
        state.header.stamp = ns_stamp(odom_stamp)
        if out is not None:
            state.heading_error_rad = out.error_rad
            state.integrator = out.integrator
            state.sliding_surface = out.sliding_surface
            state.saturated = out.saturated
        self.state_pub.publish(state)


def measurement_from_imu(msg: Imu) -> tuple[int, m.Measurement]:
    """(stamp ns, measurement) from imu/data: attitude and rates (NED/FRD); what the IMU does
    not give (position, speeds) is zero. WireError for a non-finite or unnormalized
    orientation."""
    stamp, (roll, pitch, yaw), (p, q, r) = m.imu_attitude(msg)
    return stamp, m.Measurement(0.0, 0.0, 0.0, roll, pitch, yaw, 0.0, 0.0, 0.0, p, q, r,
                                0.0, 0.0)


def main(args: list[str] | None = None) -> int:
    return run_node(HeadingController, args, kernels=(warmup.CONTROL, warmup.FRAMES))


if __name__ == '__main__':
    raise SystemExit(main())
