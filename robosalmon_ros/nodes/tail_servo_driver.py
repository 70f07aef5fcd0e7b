"""tail_servo_driver: tail-beat generator from ``tail/command`` to ``tail/servo_setpoint``.

Lock-step: one setpoint per command, stamped like it. Real time: a wall-clock timer at the servo
frame rate with the latest command; no command for ``command_timeout_s`` (a controller that
died, a link that was cut) takes the tail to neutral (no beat, no offset, rate-limited) with an
ERROR, until commands come back. A command with NaN or infinite fields is ignored (the last
good one is kept) and reported on /diagnostics: a passing WARN (Diagnostics.ignored) that clears
at the next good command, or PASSING_HOLD_S after the last bad one when none follows. Setpoints
never leave +-max_angle_deg.
"""

import math
import time
from typing import Any

from rclpy.node import Node

from robosalmon_ros.core import warmup
from robosalmon_ros.core.errors import ParameterError
from robosalmon_ros.core.gait import TailBeatLimits, TailBeatState, limit_command, tail_beat_step
from robosalmon_ros.core.gait import TailCommand as CoreCommand
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.runtime.diagnostics import Diagnostics
from robosalmon_ros.runtime.endpoints import advertise, subscribe
from robosalmon_ros.runtime.lifecycle import run_node
from robosalmon_ros.runtime.outbox import Outbox, TickAnswers
from robosalmon_ros.runtime.parameters import ParamTable
from robosalmon_ros.runtime.ticks import steady_clock

NEUTRAL = CoreCommand(0.0, 0.0, 0.0)  # no beat, no offset: the servo at its centre


class TailServoDriver(Node):
    """Tail-beat generator with angle, offset and rate limits."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('tail_servo_driver', **kwargs)
        self.table = ParamTable(self, 'tail_servo_driver', on_change=self.on_params)
        self.limits = self.make_limits(self.table.values())
        self.dt = 1.0 / self.table.value('tick_hz')
        self.state = TailBeatState()
        self.command = CoreCommand(0.0, 0.0, 0.0)
        self.pub = advertise(self, topics.SERVO_SETPOINT)
        self.answers = TickAnswers()
        subscribe(self, topics.TAIL_COMMAND, self.on_command,
                                 raw=True)
        self.diag = Diagnostics(self)
        self.diag.set(0, 'waiting for tail/command')
        self.lockstep = bool(self.table.value('lockstep'))
        self.answers.outbox = Outbox(self, self.diag, self.lockstep)
        self.command_timeout_s = float(self.table.value('command_timeout_s'))
        self.last_command_wall: float | None = None
        self.timed_out = False
        if not self.lockstep:
            self.create_timer(self.dt, self.realtime_tick, clock=steady_clock())

    @staticmethod
    def make_limits(p: dict[str, Any]) -> TailBeatLimits:
        return TailBeatLimits(
            max_angle_rad=math.radians(p['max_angle_deg']),
            max_offset_rad=max(1e-9, math.radians(p['max_offset_deg'])),
            max_amplitude_rad=max(1e-9, math.radians(p['max_amplitude_deg'])),
            max_frequency_hz=max(1e-9, p['max_frequency_hz']),
            max_rate_rad_s=p['max_rate_rad_s'],
        )

    def on_params(self, changed: dict[str, Any]) -> str | None:
        values = {**self.table.values(), **changed}
        try:
            self.limits = self.make_limits(values)
        except ParameterError as exc:
            return str(exc)
        return None

    def on_command(self, data: bytes) -> None:
        msg = self.diag.decoded(wire.decode_tail_command, data, topics.TAIL_COMMAND.name)
        if msg is None:
            return
        if self.lockstep and self.answers.repeat(msg.stamp_ns):
            return
        command = CoreCommand(*msg.values)
        try:
            limit_command(self.limits, command)
        except ParameterError as exc:
            self.diag.ignored(f'ignored {topics.TAIL_COMMAND.name}: {exc}; keeping the last one')
            if self.lockstep:  # the tick still needs its setpoint
                self.emit(msg.stamp_ns)
            return
        self.command = command
        self.last_command_wall = time.monotonic()
        self.timed_out = False
        if self.diag.message != 'running':
            self.diag.set(0, 'running')
        if self.lockstep:
            self.emit(msg.stamp_ns)

    def emit(self, stamp_ns: int) -> None:
        last = self.state.last_setpoint_rad
        self.state, setpoint, _ = tail_beat_step(self.limits, self.state, self.command, self.dt)
        self.answers.send(stamp_ns, self.pub,
                          m.joint_state_bytes(setpoint, (setpoint - last) / self.dt, stamp_ns))
        self.diag.update(setpoint_rad=setpoint)

    def realtime_tick(self) -> None:
        last = self.last_command_wall
        if (last is not None and not self.timed_out
                and time.monotonic() - last > self.command_timeout_s):
            self.timed_out = True
            self.command = NEUTRAL
            self.diag.set(2, f'no {topics.TAIL_COMMAND.name} for {self.command_timeout_s:g} s: '
                             'the tail goes to neutral')
        self.emit(self.get_clock().now().nanoseconds)


def main(args: list[str] | None = None) -> int:
    return run_node(TailServoDriver, args, kernels=(warmup.GAIT,))


if __name__ == '__main__':
    raise SystemExit(main())
