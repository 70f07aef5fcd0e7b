"""The fork server (runtime/forkserver.py): ``python -m robosalmon_ros.nodes FD``.

Loads what the node executables load (rclpy, the package, every node module, the kernels
from numba's cache), then forks one child per request that comes on the socket FD; each child
runs its node executable's main() as the executable would. Nothing here creates a ROS context
or a thread of ours before a fork. rclpy's tracing library (LTTng-UST, a copy in each ROS wheel
that links it) starts listener threads as it loads; a child has none of them, and the
library's exit handler cancelled the threads it believed it had: SIGSEGV at one early exit of
a forked node in three. So every fork goes through LTTng-UST's own fork hooks (what its
liblttng-ust-fork.so wraps fork() with: :class:`TracingFork`). The server ends when the
command closes the socket, and with the command (SIGTERM: PR_SET_PDEATHSIG); its children
then get SIGTERM, and stop as on Ctrl-C.
"""

import contextlib
import ctypes
import gc
import importlib
import os
import selectors
import signal
import socket
import sys
from dataclasses import dataclass
from typing import Any

import setproctitle

from robosalmon_ros.nodes import EXECUTABLES, _watch_parent, remember_stop_signals, watch_parent
from robosalmon_ros.runtime import forkserver
from robosalmon_ros.runtime.signals import PARENT_PID_ENV, STOP_SIGNALS


@dataclass(frozen=True)
class Request:
    """A node to start: its executable's name, argv and environment, and its log."""

    node: str
    argv: list[str]
    env: dict[str, str]
    log_fd: int


SIGSET_BYTES = 128  # glibc's sigset_t


class TracingFork:
    """LTTng-UST's fork hooks, for each copy of the library this process has loaded:
    ``before`` the fork (it blocks every signal, saving the mask), then ``after_parent`` or
    ``after_child`` (restoring it; the child's copy starts listener threads of its own)."""

    def __init__(self) -> None:
        self.libraries = []
        with open('/proc/self/maps') as maps:
            paths = {line.split()[-1] for line in maps if 'liblttng-ust-' in line}
        for path in sorted(paths):
            library = ctypes.CDLL(path)  # loaded already: the same handle
            if hasattr(library, 'ust_before_fork'):
                self.libraries.append(library)
        self.masks = [ctypes.create_string_buffer(SIGSET_BYTES) for _ in self.libraries]

    def before(self) -> None:
        for library, mask in zip(self.libraries, self.masks, strict=True):
            library.ust_before_fork(mask)

    def after_parent(self) -> None:
        for library, mask in reversed(list(zip(self.libraries, self.masks, strict=True))):
            library.ust_after_fork_parent(mask)

    def after_child(self) -> None:
        for library, mask in reversed(list(zip(self.libraries, self.masks, strict=True))):
            library.ust_after_fork_child(mask)


# not loaded here: the live view's SDK registers an exit handler that every child would run
NOT_PRELOADED = ('foxglove_bridge',)
# what Python, numpy, numba and the package read from the environment as they load: a node
# whose environment differs there from the server's is not forked (its executable runs)
IMPORT_TIME_PREFIXES = ('PYTHON', 'NUMBA_', 'OPENBLAS_', 'OMP_', 'ROBOSALMON_NO_JIT')


def preload() -> None:
    """Import the node executables' modules and load every kernel a node runs."""
    for name in EXECUTABLES:
        if name not in NOT_PRELOADED:
            importlib.import_module(f'robosalmon_ros.nodes.{name}')
    from robosalmon_ros.core import warmup

    warmup.warm_up([part for part in warmup.PARTS if part != warmup.LOOP])
    # what is loaded lives as long as the server: out of the collector's scans, so that its
    # pages stay shared with the children
    gc.collect()
    gc.freeze()


def request_of(message: dict[str, Any], fds: list[int]) -> Request | str:
    """The request in a message, or why it is none."""
    node, argv, env = message.get('node'), message.get('argv'), message.get('env')
    if len(fds) != 1:
        return f'{len(fds)} file descriptors, not one (the log)'
    if node not in EXECUTABLES:
        return f'{node!r} is no node executable'
    if not (isinstance(argv, list) and all(isinstance(a, str) for a in argv) and argv):
        return 'argv is no list of strings'
    if not (isinstance(env, dict) and all(isinstance(k, str) and isinstance(v, str)
                                          for k, v in env.items())):
        return 'env is no mapping of strings'
    loaded = sorted(k for k in {*env, *os.environ} if k.startswith(IMPORT_TIME_PREFIXES)
                    and env.get(k) != os.environ.get(k))
    if loaded:
        return f'its environment differs from the one the server loaded with: {loaded}'
    return Request(str(node), argv, env, fds[0])


def serve(sock: socket.socket) -> Request | None:
    """Fork a child for each request until the command closes the socket (None); in a child,
    the child's request."""
    children: dict[int, int] = {}  # pidfd -> pid
    tracing = TracingFork()
    server = os.getpid()
    selector = selectors.DefaultSelector()
    selector.register(sock, selectors.EVENT_READ)
    while True:
        for key, _events in selector.select():
            if key.fileobj is not sock:
                pidfd = int(key.fd)
                pid = children.pop(pidfd)
                selector.unregister(pidfd)
                os.close(pidfd)
                _, status = os.waitpid(pid, 0)
                if not reply(sock, {'exited': pid, 'code': os.waitstatus_to_exitcode(status)}):
                    return None
                continue
            try:
                got = forkserver.receive(sock)
            except (OSError, ValueError):
                got = None
            if got is None:
                return None  # the command is done (or gone)
            message, fds = got
            request = request_of(message, fds)
            if isinstance(request, str):
                for fd in fds:
                    os.close(fd)
                if not reply(sock, {'refused': request}):
                    return None
                continue
            sys.stdout.flush()
            sys.stderr.flush()
            # no stop signal lands between the fork and the child's own handlers: it waits
            blocked = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
            tracing.before()
            try:
                pid = os.fork()
            except OSError as exc:
                tracing.after_parent()
                signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
                os.close(request.log_fd)
                if not reply(sock, {'refused': f'fork failed: {exc}'}):
                    return None
                continue
            if pid == 0:
                # first: a server that dies from here on sends this child SIGTERM
                watch_parent(server)
                tracing.after_child()
                selector.close()
                sock.close()
                for fd in children:
                    os.close(fd)
                return request
            tracing.after_parent()
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
            # the child's own group, made here too (as a shell does): the command may signal
            # the group as soon as it has the pid, before the child has run its setpgid
            with contextlib.suppress(OSError):  # (ESRCH: gone already)
                os.setpgid(pid, pid)
            os.close(request.log_fd)
            pidfd = os.pidfd_open(pid)
            children[pidfd] = pid
            selector.register(pidfd, selectors.EVENT_READ)
            if not reply(sock, {'started': pid}, [pidfd]):
                return None


def reply(sock: socket.socket, message: dict[str, Any], fds: list[int] | None = None) -> bool:
    """Send ``message``; False when the command is gone."""
    try:
        forkserver.send(sock, message, fds or [])
    except OSError:
        return False
    return True


def run(request: Request) -> Any:
    """In a child: become the node process its executable would be, and run its main()."""
    os.setpgid(0, 0)
    remember_stop_signals()
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    os.dup2(request.log_fd, 1)
    os.dup2(request.log_fd, 2)
    os.close(request.log_fd)
    os.environ.clear()
    os.environ.update(request.env)
    os.environ.pop(PARENT_PID_ENV, None)  # (the server's death is watched: serve)
    module = importlib.import_module(f'robosalmon_ros.nodes.{request.node}')
    argv = list(request.argv)
    if argv[1:2] == ['-m']:  # python -m robosalmon_ros.nodes.<name> (no installed script)
        sys.argv = [str(module.__file__), *argv[3:]]
    else:
        sys.argv = argv
        argv = [sys.executable, *argv]  # a script's interpreter
    # what ps and top show for the executable: its command line, its name
    setproctitle.setproctitle(' '.join(argv))
    setproctitle.setthreadtitle(os.path.basename(sys.argv[0]).removesuffix('.py')[:15])
    return module.main()


def main(argv: list[str]) -> Any:
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # no traceback: it ends, and its children
    _watch_parent()
    if len(argv) != 2 or not (argv[1].isascii() and argv[1].isdigit()):
        print('usage: python -m robosalmon_ros.nodes FD (the fork server of a command)',
              file=sys.stderr)
        return 2
    try:
        sock = socket.socket(fileno=int(argv[1]))
    except (OSError, OverflowError) as error:  # (OverflowError: beyond any fd)
        reason = error.strerror if isinstance(error, OSError) else 'no such fd'
        print(f'python -m robosalmon_ros.nodes: fd {argv[1]} is not a socket ({reason}): '
              'only a command starts this server', file=sys.stderr)
        return 2
    if sock.family != socket.AF_UNIX or sock.type != socket.SOCK_SEQPACKET:
        print(f'python -m robosalmon_ros.nodes: fd {argv[1]} is not the Unix seqpacket '
              f'socket of a command', file=sys.stderr)
        return 2
    # finds the memory of this process's argv now, while environ is still where it was
    setproctitle.getproctitle()
    preload()
    request = serve(sock)
    return 0 if request is None else run(request)


if __name__ == '__main__':
    raise SystemExit(main(sys.argv))
