"""A node process's life: ``run_node`` (main() of every node executable: init, the node's
parameters, the kernels, spin until SIGINT/SIGTERM, teardown under a watchdog), and the nodes
that own something to release before rclpy's teardown."""

import contextlib
import faulthandler
import gc
import os
import signal
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.runtime.dds import type_propagation_problem
from robosalmon_ros.runtime.executors import SliceOverrun, SpinSlices, make_executor
from robosalmon_ros.runtime.parameters import StartupError
from robosalmon_ros.runtime.signals import StopFlag, early_stop_requested
from robosalmon_ros.runtime.supervisor import hold_to_loopback
from robosalmon_ros.runtime.teardown import TeardownWatchdog


class ClosingNode(Node):
    """A node that holds something of its own (a bag, serial ports, a thread): ``release`` lets
    it go, once, before rclpy's teardown; destroy_node releases it too, for callers that skip
    ``close``."""

    _closed = False

    def release(self) -> None:
        """Close what the node owns; runs once (by ``close``)."""

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.release()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def spin_nodes(nodes: Sequence[Node], executor: rclpy.executors.Executor | None = None,
               flag: StopFlag | None = None, exit_code: Callable[[], int] = lambda: 0) -> int:
    """Spin until SIGINT/SIGTERM, then tear down; returns ``exit_code()`` (0 by default).

    A loop of short slices, not spin(): this rclpy's EventsExecutor.spin() neither fires timers
    nor returns on a signal. ``nodes`` holds at least one node; the first carries the slice
    timer.
    """
    executor = executor or make_executor()
    context = nodes[0].context
    flag = flag or StopFlag()
    flag.install()
    slices = SpinSlices(nodes[0], 0.1, stopped=lambda: flag.stop)
    # queued, not called: the handler may interrupt the future's own lock
    flag.on_stop = lambda: executor.create_task(slices.end_slice)
    for node in nodes:
        executor.add_node(node)
    # everything built so far lives as long as the node: keep it out of the collector's scans
    gc.freeze()
    try:
        while not flag.stop and rclpy.ok(context=context):
            slices.spin(executor)
    except SliceOverrun as exc:
        nodes[0].get_logger().warning(f'{exc}: left it to stop')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        flag.on_stop = None  # a later signal has no slice to end
        executor.shutdown()
        tear_down(nodes, exit_code)
    return exit_code()


def tear_down(nodes: Sequence[Node], exit_code: Callable[[], int]) -> None:
    """Release what the nodes own (``ClosingNode.close``, untimed), then destroy them and shut
    their context down under a TeardownWatchdog armed with ``exit_code()``."""
    for node in nodes:
        if isinstance(node, ClosingNode):
            node.close()
    # what the nodes own is closed: only rclpy's teardown is left, which may hang
    watchdog = TeardownWatchdog()
    watchdog.arm(exit_code())
    try:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=nodes[0].context)
    finally:
        watchdog.disarm()


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None,
             flag: StopFlag | None = None, exit_code: Callable[[], int] = lambda: 0,
             kernels: Sequence[str] = ()) -> int:
    """main() of a node executable: init, build the node, spin, and on SIGINT/SIGTERM exit with
    ``exit_code()`` (0 by default). ``kernels``: the node runs the core's compiled steps, which
    are loaded before anything else: the parts of core/warmup.py it calls.

    A start-up error (a parameter out of range, an inconsistent configuration) is printed and
    gives exit code 2. A node that ends by itself sets ``flag.stop``.
    """
    flag = flag or StopFlag()
    flag.install()
    if early_stop_requested():
        return exit_code()  # told to stop while it was still loading: it never started
    hold_to_loopback(os.environ)
    problem = type_propagation_problem(os.environ)
    if problem:
        print(f'[WARN] {problem}', file=sys.stderr)
    # SIGUSR1 writes every thread's stack to stderr: the mission sends it to a node that does
    # not stop, before it kills it
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        rclpy.init(args=list(sys.argv if args is None else args),
                   signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:  # arguments rcl cannot parse (--ros-args, a params file)
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f'[ERROR] start-up failed: bad ROS arguments: {reason}', file=sys.stderr)
        return 2
    try:
        node = factory()
    except (StartupError, RoboSalmonError) as exc:
        print(f'[ERROR] start-up failed: {exc}', file=sys.stderr)
        # the context destroys the half-built node, whose destroy_node may trip over what
        # __init__ never set: nothing of it is needed any more
        with contextlib.suppress(Exception):
            rclpy.try_shutdown()
        return 2
    if kernels and not flag.stop:
        # the compiled steps load now, not at the first tick, which they would make late by
        # 0.3 s (a watchdog downstream counts it against a real-time graph); after the node's
        # parameters were checked, so that a refused start-up does not wait for them, and
        # while DDS discovers the node's peers. Imported here: a node without kernels (the
        # recorder, the world clock) does not load numba (0.3 s of CPU at each start-up)
        from robosalmon_ros.core.warmup import warm_up

        warm_up(kernels)
    if flag.stop:
        tear_down([node], exit_code)
        return exit_code()
    return spin_nodes([node], flag=flag, exit_code=exit_code)

