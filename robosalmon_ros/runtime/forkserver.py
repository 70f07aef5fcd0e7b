"""Node processes forked from one process that has loaded everything a node loads.

A node executable spends 0.7-1.1 s of CPU before it builds its node (Python and the entry
script 0.15 s, rclpy, numpy, numba and the package 0.5 s, the kernels from numba's cache
0.15-0.3 s); building it, the DDS participant included, takes 0.1 s. A mission's seven nodes
spent 5-7 s of CPU that way before tick 0. A :class:`ForkServer` (one per supervising command)
is a child process (``python -m robosalmon_ros.nodes``: robosalmon_ros/nodes/__main__.py) that
loads all of that once, initializes no ROS context, and forks one process per node. The child
is the node as its executable runs it: its argv, its environment, its log as stdout and
stderr, a process group of its own, SIGINT and SIGTERM remembered until run_node sets its
handlers, SIGTERM when its parent dies (the server, which gets SIGTERM when the command dies);
it runs the executable's ``main()`` and exits as the executable would.

The protocol is one message per datagram on a SOCK_SEQPACKET socket pair, JSON with file
descriptors beside it: the command sends ``{'node', 'argv', 'env'}`` with the log's fd; the
server answers ``{'started': pid}`` with a pidfd of the child (signals go to that process
and no other, even after its PID is reused), or ``{'refused': why}``; when a child exits the
server reaps it and sends ``{'exited': pid, 'code': c}`` (``subprocess``'s convention: -N for
signal N).

``NODE_START_ENV=exec`` starts every node from its executable instead.
"""

import contextlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

NODE_START_ENV = 'ROBOSALMON_NODE_START'  # 'exec': no fork server
SERVER_MODULE = 'robosalmon_ros.nodes'  # its __main__ is the server
MESSAGE_MAX_BYTES = 1 << 20
# wall seconds a start waits for the server's answer: the first waits for its loading (1-2 s
# idle, several on a loaded 2-core machine)
ANSWER_TIMEOUT_S = 120.0
# wall seconds the server gets to exit once the command closed its socket
CLOSE_WAIT_S = 5.0
# a child whose exit the server never reported (the server died): its code is unknown
LOST_CODE = 255


class NodeProcess(Protocol):
    """What a supervisor needs of a node's process (subprocess.Popen has it)."""

    pid: int
    returncode: int | None

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...

    def send_signal(self, sig: int) -> None: ...

    def kill(self) -> None: ...


def send(sock: socket.socket, message: Mapping[str, Any], fds: Sequence[int] = ()) -> None:
    socket.send_fds(sock, [json.dumps(message).encode()], list(fds))


def receive(sock: socket.socket) -> tuple[dict[str, Any], list[int]] | None:
    """The next message and its fds; None when the other end closed."""
    data, fds, _flags, _address = socket.recv_fds(sock, MESSAGE_MAX_BYTES, 4)
    for fd in fds:  # (recvmsg leaves them inheritable: into any process started later)
        os.set_inheritable(fd, False)
    if not data:
        for fd in fds:
            os.close(fd)
        return None
    return json.loads(data), fds


def readable(fds: Sequence[int], timeout_s: float | None) -> list[int]:
    """The fds of ``fds`` that are readable within ``timeout_s`` (None: no limit); poll(2), not
    select(2), which fails on fds beyond 1023."""
    poller = select.poll()
    for fd in fds:
        poller.register(fd, select.POLLIN)
    timeout_ms = None if timeout_s is None else max(0, int(timeout_s * 1000))
    return [fd for fd, _events in poller.poll(timeout_ms)]


def wanted(env: Mapping[str, str]) -> bool:
    """Whether the nodes of a command with environment ``env`` are forked (not
    ``NODE_START_ENV=exec``)."""
    return env.get(NODE_START_ENV, '') != 'exec'


class ForkedNode:
    """A node process the server forked: the part of subprocess.Popen a supervisor uses."""

    def __init__(self, server: 'ForkServer', pid: int, pidfd: int, args: Sequence[str]) -> None:
        self.server = server
        self.pid = pid
        self.pidfd = pidfd
        self.args = list(args)
        self.returncode: int | None = None
        self.lost = False  # the server died before it reported this child's exit
        self.gone_since: float | None = None  # seen gone (its pidfd), its exit not reported

    def poll(self) -> int | None:
        if self.returncode is None:
            self.server.collect(0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        self.server.collect(0.0)
        while self.returncode is None:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            self.server.collect(left if left is None else min(left, 0.5))
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is not None:
            return  # as Popen: an exited child gets nothing
        with contextlib.suppress(ProcessLookupError):  # it exited; the server reports it
            signal.pidfd_send_signal(self.pidfd, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def exited(self, code: int, lost: bool = False) -> None:
        self.returncode = code
        self.lost = lost
        os.close(self.pidfd)


class ForkServer:
    """The command's side of the server: starts it (at once, so that it loads while the
    command builds its own graph), asks it for nodes, collects their exits."""

    def __init__(self, env: Mapping[str, str], log: Path) -> None:
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.log = log
        log.parent.mkdir(parents=True, exist_ok=True)
        with log.open('wb') as log_file:
            # -P: the command's working folder is not searched for modules (a checkout there
            # would otherwise be what the nodes run)
            self.proc = subprocess.Popen(
                [sys.executable, '-P', '-m', SERVER_MODULE, str(theirs.fileno())], env=dict(env),
                pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL, stdout=log_file,
                stderr=subprocess.STDOUT, process_group=0)
        theirs.close()
        self.sock: socket.socket | None = ours
        self.nodes: dict[int, ForkedNode] = {}
        self.problem: str | None = None  # why it serves no more
        self.refusal: str | None = None  # why it took the last node it did not start

    def start(self, node: str, argv: Sequence[str], env: Mapping[str, str], log_fd: int
              ) -> ForkedNode | None:
        """A child running node executable ``node`` as ``argv``; None when the server cannot
        (``refusal`` says why for this node, ``problem`` for every node from now on): the
        caller starts the executable instead."""
        if self.sock is None:
            return None
        try:
            send(self.sock, {'node': node, 'argv': list(argv), 'env': dict(env)}, [log_fd])
        except OSError as exc:  # (a request too big for one datagram): this node only
            self.refusal = f'the fork server cannot take {node}: {exc}'
            return None
        try:
            return self.answer(node, argv)
        except BaseException as exc:
            # an answer left unread would be taken for the next node's
            self.give_up(f'the fork server was left unanswered ({type(exc).__name__})')
            raise

    def answer(self, node: str, argv: Sequence[str]) -> ForkedNode | None:
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        while self.sock is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                self.give_up(f'no answer from the fork server in {ANSWER_TIMEOUT_S:g} s')
                return None
            if not readable([self.sock.fileno()], left):
                continue
            try:
                got = receive(self.sock)
            except (OSError, ValueError) as exc:
                self.give_up(f'the fork server is unreachable: {exc}')
                return None
            if got is None:
                self.lost()
                return None
            message, fds = got
            if 'started' in message and fds:
                child = ForkedNode(self, int(message['started']), fds[0], argv)
                self.nodes[child.pid] = child
                return child
            if 'refused' in message:  # this node only
                self.refusal = f"the fork server refused {node}: {message['refused']}"
                return None
            self.apply(message, fds)
        return None

    def apply(self, message: Mapping[str, Any], fds: Sequence[int] = ()) -> None:
        if 'exited' in message:
            child = self.nodes.get(int(message['exited']))
            if child is not None and child.returncode is None:
                child.exited(int(message['code']))
        for fd in fds:  # a child nobody asked for (cannot happen): it does not run on
            with contextlib.suppress(OSError):
                signal.pidfd_send_signal(fd, signal.SIGKILL)
            os.close(fd)

    def collect(self, timeout_s: float | None) -> None:
        """Apply the exits the server reported, waiting up to ``timeout_s`` for one; a child
        gone for CLOSE_WAIT_S without its exit reported (a server stopped, or stuck), and
        once the server is gone every child gone, is lost: its code unknown."""
        running = {c.pidfd: c for c in self.nodes.values() if c.returncode is None}
        fds = [*([] if self.sock is None else [self.sock.fileno()]), *running]
        if not fds:
            if timeout_s:
                time.sleep(min(timeout_s, 0.1))
            return
        ready = readable(fds, timeout_s)
        if self.sock is not None and self.sock.fileno() in ready:
            self.read_reports()
        now = time.monotonic()
        waiting = False  # for the report of a child seen gone
        for fd in ready:
            child = running.get(fd)
            if child is None or child.returncode is not None:
                continue
            if self.sock is None:
                child.exited(LOST_CODE, lost=True)
                continue
            child.gone_since = child.gone_since or now
            if now - child.gone_since > CLOSE_WAIT_S:
                self.problem = self.problem or 'the fork server did not report an exit'
                child.exited(LOST_CODE, lost=True)
            else:
                waiting = True
        if waiting and timeout_s:  # its pidfd stays readable: no busy loop meanwhile
            time.sleep(min(timeout_s, 0.02))

    def read_reports(self) -> None:
        """The server's messages waiting on the socket."""
        try:
            while self.sock is not None and readable([self.sock.fileno()], 0.0):
                got = receive(self.sock)
                if got is None:
                    self.lost()
                    return
                self.apply(*got)
        except (OSError, ValueError) as exc:
            self.give_up(f'the fork server is unreachable: {exc}')

    def give_up(self, problem: str) -> None:
        self.problem = self.problem or problem
        self.lost()

    def lost(self) -> None:
        """The server is gone (or given up): its children got SIGTERM with it (their parent
        died); their exits are seen on their pidfds, their codes are unknown."""
        if self.problem is None:
            try:  # its socket closed as it died: it is about to be reaped
                code: int | None = self.proc.wait(timeout=CLOSE_WAIT_S)
            except subprocess.TimeoutExpired:
                code = None
            self.problem = f'the fork server exited with code {code} (see {self.log})'
        if self.sock is not None:
            self.sock.close()  # it exits on that, and its children get SIGTERM
            self.sock = None

    def close(self) -> None:
        """End the server (after its children): it exits when its socket closes."""
        if self.sock is not None:
            self.sock.close()
            self.sock = None
        try:
            self.proc.wait(timeout=CLOSE_WAIT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        with contextlib.suppress(OSError):
            if self.log.stat().st_size == 0:
                self.log.unlink()
