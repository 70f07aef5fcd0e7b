"""Time in the graph: the steady clock of time-outs, lock-step ticks and their stamps, the run's
seconds from stamps."""

import time

from builtin_interfaces.msg import Time
from rclpy.clock import Clock, ClockType

from robosalmon_ros.core.units import NS_PER_S

STEADY = ClockType.STEADY_TIME


def steady_clock() -> Clock:
    """A wall clock that sim time never touches (time-outs, diagnostics cadence)."""
    return Clock(clock_type=STEADY)


def tick_ns(tick_hz: float) -> int:
    """Length of one tick in integer nanoseconds (tick k is stamped k * tick_ns exactly)."""
    return round(NS_PER_S / tick_hz)


# a lock-step input stamped further ahead of its node's tick than this is ignored (a garbage
# stamp): the plant advances one tick at a time, and a node would keep it, or step to it, for ever
MAX_TICKS_AHEAD = 1000


def tick_of(stamp_ns: int, tick_len_ns: int) -> int:
    """The tick a lock-step stamp belongs to (stamps are k * tick_len_ns; rounding absorbs a
    stamp that went through floating point)."""
    return round(stamp_ns / tick_len_ns)


class RunTime:
    """Seconds since the run began, from message stamps (schedules, log lines): a lock-step
    stamp is sim time from tick 0 already; a real-time stamp is the wall clock, counted from
    the first one seen."""

    def __init__(self, lockstep: bool) -> None:
        self.lockstep = lockstep
        self.first_ns: int | None = None

    def seconds(self, stamp_ns: int) -> float:
        if self.lockstep:
            return stamp_ns * 1e-9
        if self.first_ns is None:
            self.first_ns = stamp_ns
        return (stamp_ns - self.first_ns) * 1e-9


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_stamp(ns: int) -> Time:
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)

def wall_seconds() -> float:
    return time.monotonic()
