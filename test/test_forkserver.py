"""A command's node processes forked from its fork server (runtime/forkserver.py): each is the
process its executable would be (argv, environment, log, process group, exit code, title),
stops on a signal however early it comes, and stops when the server dies, which the
supervisor says."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from graph_helpers import is_fork_server, ros_env

from robosalmon_ros.runtime import forkserver
from robosalmon_ros.runtime.forkserver import ForkedNode
from robosalmon_ros.runtime.supervisor import Supervisor, executable

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

REAL_TIME = ['--ros-args', '-p', 'lockstep:=false', '-r', '__ns:=/forked']


def node_names(timeout_s: float, wanted: str) -> set[tuple[str, str]]:
    """The graph's (name, namespace) pairs, polled until ``wanted`` is among the names."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('forkserver_probe', context=context)
        deadline = time.monotonic() + timeout_s
        names = set(node.get_node_names_and_namespaces())
        while wanted not in {n for n, _ in names} and time.monotonic() < deadline:
            time.sleep(0.1)
            names = set(node.get_node_names_and_namespaces())
        node.destroy_node()
        return names
    finally:
        rclpy.try_shutdown(context=context)


def test_a_forked_node_is_the_process_its_executable_would_be(tmp_path: Path) -> None:
    children = Supervisor(tmp_path, ros_env(tmp_path), REAL_TIME)
    proc = children.start('heading_controller')
    refused = children.start('bad_controller', ['-p', 'tick_hz:=-5.0'], node='heading_controller')
    assert isinstance(proc, ForkedNode) and isinstance(refused, ForkedNode)
    assert children.server is not None
    assert os.getppid() != proc.pid and is_fork_server(children.server.proc.pid)
    # its own process group (a terminal's Ctrl-C reaches the command only), its title
    assert os.getpgid(proc.pid) == proc.pid
    title = Path(f'/proc/{proc.pid}/cmdline').read_bytes().decode().rstrip('\0')
    assert title.split()[1:] == [*executable('heading_controller')[-1:], *REAL_TIME]
    assert Path(f'/proc/{proc.pid}/comm').read_text().strip() == 'heading_control'
    # its environment: on this test's domain, under its name and namespace
    assert ('heading_controller', '/forked') in node_names(60.0, 'heading_controller')
    # a refused start-up: exit 2 and the reason in its log, as from the executable
    assert refused.wait(timeout=60.0) == 2
    assert '[ERROR] start-up failed' in children.log('bad_controller').read_text()
    assert children.problem() == (f'bad_controller exited with code 2 (see '
                                  f'{children.log("bad_controller")})')
    # what the server cannot take is refused for that node alone: a request beyond one
    # datagram, an environment that differs where Python and the package read it as they load
    assert not os.get_inheritable(proc.pidfd)  # (nor leaks into a process started later)
    env = ros_env(tmp_path)
    with children.log('x').open('wb') as log:
        assert children.server.start('heading_controller', ['x'], {**env, 'BIG': 'x' * 300_000},
                                     log.fileno()) is None
        assert 'cannot take heading_controller' in str(children.server.refusal)
        assert children.server.start('heading_controller', ['x'],
                                     {**env, 'ROBOSALMON_NO_JIT': '1'}, log.fileno()) is None
        assert "differs from the one the server loaded with: ['ROBOSALMON_NO_JIT']" in str(
            children.server.refusal)
    assert children.server.problem is None  # it serves on
    server = children.server.proc
    assert proc.poll() is None and server.poll() is None
    assert children.stop() == {'heading_controller': 0, 'bad_controller': 2}
    assert server.poll() is not None and children.server is None
    assert not (tmp_path / 'fork_server.log').exists()  # nothing was written to it


def test_a_stop_signal_at_once_after_the_start_ends_the_node(tmp_path: Path) -> None:
    """A SIGINT or SIGTERM between the fork and run_node's handlers is remembered (as the
    executable's robosalmon_ros/nodes/__init__.py does): the node exits 0, no traceback. (A
    node that exits so early ran into LTTng-UST's exit handler, which cancelled listener
    threads the child never had: SIGSEGV in one exit of three.)"""
    children = Supervisor(tmp_path, ros_env(tmp_path), REAL_TIME)
    procs = []
    for i in range(6):
        procs.append(children.start(f'stopped{i}', node='los_guidance'))
        time.sleep(0.03 * i)
        procs[-1].send_signal(signal.SIGTERM if i % 2 else signal.SIGINT)
    assert [proc.wait(timeout=60.0) for proc in procs] == [0] * 6
    for i in range(6):
        assert 'Traceback' not in children.log(f'stopped{i}').read_text()
    children.stop()


def test_the_nodes_of_a_killed_fork_server_stop_and_the_supervisor_says_so(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # a command run in a folder that holds a package of the same name: the server loads the
    # installed one (python -P), not what the working folder holds
    (tmp_path / 'robosalmon_ros').mkdir()
    (tmp_path / 'robosalmon_ros' / '__init__.py').write_text('raise ImportError("the cwd")\n')
    monkeypatch.chdir(tmp_path)
    children = Supervisor(tmp_path, ros_env(tmp_path), REAL_TIME)
    proc = children.start('heading_controller')
    assert isinstance(proc, ForkedNode) and children.server is not None
    server = children.server.proc
    os.kill(server.pid, signal.SIGKILL)
    # its children get SIGTERM from the kernel (their parent died) and stop as on Ctrl-C
    assert proc.wait(timeout=60.0) == forkserver.LOST_CODE
    problem = children.problem()
    assert problem is not None and 'heading_controller exited, its code unknown: the fork ' \
        'server exited with code -9' in problem, problem
    assert 'Traceback' not in children.log('heading_controller').read_text()
    assert 'heading_controller: its code unknown (the fork server exited with code -9' in str(
        children.unclean({'heading_controller': forkserver.LOST_CODE}))
    # the next node starts from its executable, said once
    later = children.start('los_guidance')
    assert isinstance(later, subprocess.Popen)
    assert children.stop()['los_guidance'] == 0


@pytest.mark.parametrize('fd_source', ['closed', 'file', 'tcp', 'huge'])
def test_the_server_started_by_hand_on_a_wrong_fd_is_exit_2_in_one_line(
        tmp_path: Path, fd_source: str) -> None:
    """Only a command starts the fork server, on its end of a seqpacket pair: a user who runs
    it by hand, on any other fd, gets one line and exit 2, no traceback."""
    keep: list[int] = []
    if fd_source == 'file':
        fd = os.open(tmp_path / 'plain', os.O_RDWR | os.O_CREAT)
    elif fd_source == 'tcp':
        tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        fd = tcp.detach()
    elif fd_source == 'huge':
        fd = 10 ** 20  # beyond a C int: int() takes it, socket() overflowed
    else:
        fd = 99
    if fd_source not in ('closed', 'huge'):
        keep.append(fd)
    try:
        result = subprocess.run(
            [sys.executable, '-P', '-m', forkserver.SERVER_MODULE, str(fd)],
            pass_fds=keep, capture_output=True, text=True, timeout=60,
            env=ros_env(tmp_path))
    finally:
        for opened in keep:
            os.close(opened)
    assert result.returncode == 2, result.stderr
    assert 'Traceback' not in result.stderr
    assert f'fd {fd} is not' in result.stderr and len(result.stderr.splitlines()) == 1
