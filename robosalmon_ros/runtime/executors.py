"""Executors and how the package spins them: the events executor, in slices of wall time that a
timer ends (so that conditions are checked between slices and a signal ends a slice)."""

import time
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future

from robosalmon_ros.runtime.ticks import steady_clock


def make_executor(context: rclpy.Context | None = None) -> rclpy.executors.Executor:
    """The events executor (of ``context``, default the global one): several times the
    single-threaded executor's message rate."""
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def spin_slices_until(executor: rclpy.executors.Executor, slices: 'SpinSlices',
                      predicate: Callable[[], bool], timeout_s: float) -> bool:
    """Spin in slices until ``predicate()`` or the time-out (wall clock); True when it held."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        slices.spin(executor)
    return True


# slice ends a stopped spin may miss before it is ended by an exception from the slice timer
STOP_MISSED_SLICES = 5


class SliceOverrun(ExternalShutdownException):
    """A stop the executor did not return for: raised by the slice timer's callback, which the
    executor passes on out of its spin."""


class SpinSlices:
    """Spins an executor in slices of wall time that a steady-clock timer on ``node`` ends.

    Not spin_once: this rclpy's EventsExecutor returns to Python after every callback in
    spin_once (and checks the context each time), about 6 us a delivery, while
    spin_until_future_complete stays in C++ between callbacks. Its timeout is no bound under
    load (it returns only when the queue runs dry), so the timer completes the future.

    ``stopped``: once it is true, a slice whose end the executor did not return for (seen on a
    loaded machine: a plant still in its spin 15 s after SIGINT, its slice long complete) is
    left by raising SliceOverrun from the timer, after STOP_MISSED_SLICES ends.
    """

    def __init__(self, node: Node, period_s: float,
                 stopped: Callable[[], bool] | None = None) -> None:
        self.period_s = period_s
        self.future: Future[None] = Future()
        self.stopped = stopped
        self.missed = 0
        self.timer = node.create_timer(period_s, self.end_slice, clock=steady_clock())

    def end_slice(self) -> None:
        if not self.future.done():
            self.future.set_result(None)
            return
        if self.stopped is not None and self.stopped():
            self.missed += 1
            if self.missed >= STOP_MISSED_SLICES:
                raise SliceOverrun(f'the executor did not return from a stopped spin for '
                                   f'{self.missed} slices of {self.period_s:g} s')

    def spin(self, executor: rclpy.executors.Executor) -> None:
        """Run callbacks until the next timer tick (at most ``period_s``, about)."""
        self.future = Future()
        self.missed = 0
        executor.spin_until_future_complete(self.future, timeout_sec=self.period_s)
