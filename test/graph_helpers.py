"""Helpers of the graph tests: real node processes over DDS on this worker's ROS domain."""

import atexit
import importlib
import os
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any
from unittest import mock

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from robosalmon_ros.interface.graph import SIM_NODES
from robosalmon_ros.runtime.forkserver import SERVER_MODULE, ForkServer, NodeProcess
from robosalmon_ros.runtime.supervisor import dies_with_this_process

if TYPE_CHECKING:
    from robosalmon_ros.hardware.fake_board import FakeBoard

REPO = Path(__file__).resolve().parent.parent
BIN = REPO / 'install' / 'robosalmon_ros' / 'lib' / 'robosalmon_ros'
SIM_YAML = REPO / 'config' / 'sim.yaml'
NODES = SIM_NODES  # the five nodes of the simulated graph


def ros_env(tmp: Path) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'  # the profile holds DDS to loopback
    env['ROS_LOG_DIR'] = str(tmp / 'ros_log')
    env['FASTDDS_DEFAULT_PROFILES_FILE'] = str(REPO / 'config' / 'fastdds.xml')
    env.pop('RMW_IMPLEMENTATION', None)
    return env


_SERVER: list[ForkServer] = []  # this worker's fork server, once a test started a node


def fork_server() -> ForkServer:
    """This pytest process's fork server (runtime/forkserver.py), as a command has its own:
    loaded once, it forks the nodes the tests start by hand. It ends with this process."""
    if not _SERVER or _SERVER[0].sock is None:
        if not _SERVER:
            atexit.register(_close_fork_server)
        folder = Path(tempfile.mkdtemp(prefix='robosalmon-test-forkserver-'))
        _SERVER[:] = [ForkServer(dies_with_this_process(ros_env(folder)),
                                 folder / 'fork_server.log')]
    return _SERVER[0]


def _close_fork_server() -> None:
    _SERVER[0].close()
    shutil.rmtree(_SERVER[0].log.parent, ignore_errors=True)


def start_node(name: str, namespace: str, tmp: Path, *extra: str, forked: bool = True
               ) -> NodeProcess:
    """One node as `ros2 run robosalmon_ros <name>` runs it: the installed executable's
    process, forked from this worker's fork server (test_forkserver.py: the process the
    executable would be), or the executable itself (``forked=False``)."""
    exe = BIN / name
    assert exe.is_file(), f'{exe} missing: run make setup'
    argv = [str(exe), '--ros-args', '--params-file', str(SIM_YAML), '-r', f'__ns:={namespace}',
            *extra]
    with (tmp / f'{name}.log').open('wb') as log:
        proc = fork_server().start(name, argv, ros_env(tmp), log.fileno()) if forked else None
        if proc is not None:
            return proc
        return subprocess.Popen(argv, env=ros_env(tmp), stdout=log, stderr=subprocess.STDOUT)


ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'


def descendants(pid: int) -> list[int]:
    """Every live process below ``pid``: its children, theirs, ..."""
    found: list[int] = []
    todo = [pid]
    while todo:
        parent = todo.pop(0)
        for task in Path(f'/proc/{parent}/task').glob('*'):
            try:
                found_here = [int(p) for p in (task / 'children').read_text().split()]
            except OSError:
                continue
            found.extend(found_here)
            todo.extend(found_here)
    return found


def is_fork_server(pid: int) -> bool:
    """Whether ``pid`` is a command's fork server (``python -m robosalmon_ros.nodes FD``)."""
    try:
        words = Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').split()
    except OSError:
        return False
    return b'-m' in words[:-1] and words[words.index(b'-m') + 1] == SERVER_MODULE.encode()


def node_processes(pid: int) -> list[int]:
    """The node processes a command ``pid`` runs: its descendants but its fork server."""
    return [p for p in descendants(pid) if not is_fork_server(p)]
# a plant started by hand waits at tick 0 for sim/start; tests that need no start pass this
START_AUTO = ('-p', 'start:=auto')


def start_graph(namespace: str, tmp: Path) -> str:
    """`robosalmon start --namespace NS` as a user types it (relative NS); its output."""
    done = subprocess.run([str(ROBOSALMON), 'start', '--namespace', namespace.lstrip('/'),
                           '--timeout', '60'], env=ros_env(tmp), capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def stop(procs: dict[str, NodeProcess], timeout_s: float = 20.0) -> dict[str, int]:
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    codes = {}
    for name, proc in procs.items():
        try:
            codes[name] = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            codes[name] = -999
    return codes


def node_factory(name: str) -> Callable[[], Node]:
    """What node executable ``name``'s main() hands run_node: the callable that builds it."""
    module = importlib.import_module(f'robosalmon_ros.nodes.{name}')
    captured: list[Callable[[], Node]] = []

    def capture(factory: Callable[[], Node], *_args: Any, **_kwargs: Any) -> int:
        captured.append(factory)
        return 0

    with mock.patch.object(module, 'run_node', capture):
        module.main([])
    return captured[0]


@contextmanager
def built_node(name: str, *ros_args: str) -> Iterator[Node]:
    """Node ``name`` built in this process as its executable builds it: its own factory, in the
    global rclpy context initialised with ``--ros-args *ros_args`` as a command line gives
    them (rcl parses ``-p`` and params files), then destroyed. What a start-up checks (its
    parameter table, its configuration) without the cost of a process; the factory's
    StartupError comes out as it is."""
    from rclpy.signals import SignalHandlerOptions

    factory = node_factory(name)
    rclpy.init(args=[name, '--ros-args', *ros_args],
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = factory()
    except BaseException:
        rclpy.try_shutdown()  # (it destroys the half-built node: that must not fail either)
        raise
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


@contextmanager
def ros_node(name: str, namespace: str) -> Iterator[tuple[Node, SingleThreadedExecutor]]:
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node(name, namespace=namespace, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def spin_until(executor: SingleThreadedExecutor, predicate: Callable[[], bool],
               timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=0.02)
    return predicate()


def wait_for_status(names: set[str], timeout_s: float = 60.0,
                    proc: NodeProcess | None = None) -> set[str]:
    """Wait until each node of ``names`` (``/ns/node``) has said its status on /diagnostics,
    which it does once it spins (or ``proc`` ended, or the time-out); returns those heard."""
    from diagnostic_msgs.msg import DiagnosticArray

    heard: set[str] = set()

    def on_diagnostics(msg: DiagnosticArray) -> None:
        heard.update(status.name for status in msg.status)

    with ros_node('status_probe', '/') as (node, executor):
        node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 50)
        spin_until(executor, lambda: names <= heard or (
            proc is not None and proc.poll() is not None), timeout_s)
    return heard & names


@contextmanager
def board_and_bridge(tmp: Path, namespace: str, *params: str
                     ) -> Iterator[tuple['FakeBoard', subprocess.Popen[bytes]]]:
    """The board emulator on real pseudo-terminals and a hardware_bridge on them (``params``:
    its ``-p`` values); the bridge must exit 0 when it is stopped."""
    from robosalmon_ros.hardware.fake_board import BoardModel, FakeBoard

    board = FakeBoard(BoardModel(heading=True), tmp / 'ports')
    board.start()
    args = [str(BIN / 'hardware_bridge'), '--ros-args', '-r', f'__ns:={namespace}',
            '-p', f'pololu_port:={tmp / "ports" / "pololu"}',
            '-p', f'pic_port:={tmp / "ports" / "pic"}']
    for p in params:
        args += ['-p', p]
    bridge = subprocess.Popen(args, env=ros_env(tmp), stdout=(tmp / 'bridge.log').open('wb'),
                              stderr=subprocess.STDOUT)
    try:
        yield board, bridge
    finally:
        code = stop({'bridge': bridge})['bridge']
        board.stop()
        assert code == 0, (tmp / 'bridge.log').read_text()


def failed_line(stderr: str) -> str:
    """The command's FAILED line ('robosalmon mission: FAILED: ...'), or '' when none."""
    return next((line for line in stderr.splitlines() if 'FAILED' in line), '')
