"""What every graph run shares: its ROS environment, a context and executor of its own, the
supervisor of its node processes, its phases' wall times, and the teardown in one order.

A run opens a :class:`GraphSession`, adds its own nodes, starts the node processes, spins until
the graph is ready and again until the run is done; leaving the ``with`` block stops the node
processes first (SIGINT, in the supervisor's order), then the executor, this process's nodes
(the last added first) and the context. The exit codes and the phase marks stay on the session
for the outcome.
"""

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import TypeVar

import rclpy
from rclpy.node import Node

from robosalmon_ros.missions.outcome import phase_times
from robosalmon_ros.runtime.executors import make_executor
from robosalmon_ros.runtime.signals import StopFlag
from robosalmon_ros.runtime.supervisor import Supervisor, use_ros_environment

N = TypeVar('N', bound=Node)
SPIN_STEP_S = 0.05  # wall seconds of one spin_once of spin_until


class GraphSession:
    """One graph run's ROS side (a context manager).

    ``name``: the process's own name in the context's arguments; ``node_args``: the arguments
    every node process gets (a params file, the namespace); ``context_args``: this process's
    context's own; ``stop``: the run's stop flag, whose ``on_stop`` the session clears before
    the teardown (a later signal has nothing to end); ``preload``: start the fork server at
    once (a run whose nodes are all composed here starts it only if it starts a child)."""

    def __init__(self, name: str, out_dir: Path, domain_id: int | None,
                 node_args: Sequence[str] = (), context_args: Sequence[str] = (),
                 stop: StopFlag | None = None, preload: bool = True) -> None:
        self.env = use_ros_environment(domain_id, out_dir / 'log')
        self.children = Supervisor(out_dir, self.env, list(node_args))
        if preload:  # (not for a graph composed here: its server would load for nothing)
            self.children.preload()  # the fork server loads while this process builds its nodes
        self.stop = stop
        self.context = rclpy.Context()
        rclpy.init(args=[name, *context_args], context=self.context)
        self.executor = make_executor(self.context)
        self.nodes: list[Node] = []
        self.marks: dict[str, float] = {'begin': time.monotonic()}
        self.exit_codes: dict[str, int | None] = {}

    def __enter__(self) -> 'GraphSession':
        return self

    def __exit__(self, _type: type[BaseException] | None, _value: BaseException | None,
                 _traceback: TracebackType | None) -> None:
        self.close()

    def add(self, node: N) -> N:
        """A node of this process, spun by the session's executor and destroyed with it."""
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def mark(self, phase: str) -> None:
        """The wall time a phase begins (``start``: tick 0; ``collected``: the run's rows)."""
        self.marks[phase] = time.monotonic()

    def spin_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Spin in short steps until ``done()`` (checked between steps) or the time-out (wall
        seconds); True when ``done()`` held."""
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=SPIN_STEP_S)
        return True

    def close(self) -> None:
        """The teardown, once: the node processes, the executor, this process's nodes, the
        context."""
        if 'end' in self.marks:
            return
        if self.stop is not None:
            self.stop.on_stop = None
        self.mark('end')
        self.exit_codes = self.children.stop()
        self.executor.shutdown()
        for node in reversed(self.nodes):
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.mark('stopped')

    def phase_times(self) -> dict[str, float]:
        """Wall seconds of the run's phases (once the run is collected)."""
        if 'collected' not in self.marks:
            self.mark('collected')
        return phase_times(self.marks)
