"""The child node processes of a command (``mission``, ``mission --hil``, ``replay-check``).

One :class:`Supervisor` starts each node as ``ros2 run`` would (the installed executable, the
command's ROS arguments, one log per node in the run folder), tells the command when one has
exited, and stops them in order: SIGINT to the tick's source (the plant, or a replayer), so
that no tick starts after the run's end, then to the rest of the graph, then to the recorder
once the graph is quiet (so it writes what is still on its way); a node stopped by a signal
(SIGSTOP) is continued after its SIGINT; a node still running ``timeout_s`` later gets SIGUSR1
(it writes its threads' stacks to its log) and then SIGKILL. A child not yet far enough into
its start to have a handler (a SIGINT would end a node executable with a KeyboardInterrupt, or
be lost where the child inherited SIG_IGN from this process) gets it once it has one.

A node is forked from the command's fork server (runtime/forkserver.py), which has loaded what
every node loads: its start costs a tenth of the CPU. A child with a command of its own, or
any node when the server cannot serve (``ROBOSALMON_NODE_START=exec``), runs its executable.

Each node runs in a process group of its own, so a terminal's Ctrl-C (SIGINT to the foreground
group) reaches the command only, and the command stops the nodes in order. A node watches its
parent (``PARENT_PID_ENV``: robosalmon_ros/nodes/__init__.py sets PR_SET_PDEATHSIG), so that a
command killed with SIGKILL leaves no node running: each gets SIGTERM and ends as on Ctrl-C.
"""

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, MutableMapping, Sequence
from pathlib import Path

from robosalmon_ros.interface.config import config_dir
from robosalmon_ros.runtime import forkserver
from robosalmon_ros.runtime.dds import clean_stale_shm
from robosalmon_ros.runtime.forkserver import ForkedNode, ForkServer, NodeProcess
from robosalmon_ros.runtime.signals import (
    PARENT_PID_ENV,
    process_stat,
    signal_caught,
    signal_ignored,
)

REPO = Path(__file__).resolve().parents[2]
DDS_PROFILE = 'fastdds.xml'
# two hosts (vehicle and shore): UDP on every interface, no shared memory
NETWORK_DDS_PROFILE = 'fastdds_network.xml'
RECORDER = 'mcap_recorder'
# the nodes whose messages start a tick: stopped (and waited for) before the others, or the
# graph runs on for as long as they take to stop (a loaded host: seconds of sim time)
TICK_SOURCES = ('plant_simulator', 'mcap_replayer', 'world_clock')
# wall time the recorder gets, after the graph stopped, for the messages still queued for it
RECORDER_DRAIN_S = 0.3
# wall seconds a node that did not stop gets to write its stacks before SIGKILL
STACK_DUMP_WAIT_S = 0.5
STOP_TIMEOUT_S = 15.0
FORK_SERVER_LOG = 'fork_server.log'  # in the run folder while it runs; kept if not empty
# wall seconds the stop waits for a child to listen to SIGINT: a node executable still
# starting has no handler until its Python runs robosalmon_ros/nodes/__init__.py (well within
# a second on a loaded machine), and ignores SIGINT until then when its parent did (a
# background job)
LISTEN_WAIT_S = 5.0
# what a node's log holds when its rclpy teardown hung and was cut short (runtime/teardown.py)
TEARDOWN_HANG = re.compile(r'^Timeout \([0-9:.]+\)!$', re.MULTILINE)
# what a ROS context created in this process reads from the environment
IN_PROCESS_KEYS = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', 'ROS_DOMAIN_ID',
                   'FASTDDS_DEFAULT_PROFILES_FILE', 'ROS_STATIC_PEERS')


def executable(name: str) -> list[str]:
    """The command that runs a node: the installed executable as ``ros2 run`` would find it."""
    for prefix in (REPO / 'install' / 'robosalmon_ros', Path(sys.prefix)):
        path = prefix / 'lib' / 'robosalmon_ros' / name
        if path.is_file() and os.access(path, os.X_OK):
            return [str(path)]
    return [sys.executable, '-m', f'robosalmon_ros.nodes.{name}']


def stopped_by_signal(pid: int) -> bool:
    """Whether process ``pid`` is stopped (state T: SIGSTOP, SIGTSTP): a SIGINT waits until
    it is continued."""
    fields = process_stat(pid)
    return fields is not None and fields[:1] == ['T']


def is_tick_source_exit(problem: str) -> bool:
    """Whether :meth:`Supervisor.problem`'s line is about a tick source (the child's node
    executable, last in its name: ``fish1/plant_simulator``)."""
    return problem.partition(' ')[0].rpartition('/')[2] in TICK_SOURCES


def dies_with_this_process(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """``env`` for a node child that gets SIGTERM when this process dies, SIGKILL included
    (the node reads ``PARENT_PID_ENV``: robosalmon_ros/nodes/__init__.py)."""
    env[PARENT_PID_ENV] = str(os.getpid())
    return env


def dds_profile(name: str = DDS_PROFILE) -> Path | None:
    """A shipped Fast DDS profile: config/fastdds.xml (every socket on 127.0.0.1) by default."""
    try:
        path = config_dir() / name
    except FileNotFoundError:
        return None
    return path if path.is_file() else None


def _is_profile(env: MutableMapping[str, str], profile: Path | None) -> bool:
    try:
        return profile is not None and Path(env['FASTDDS_DEFAULT_PROFILES_FILE']).resolve() \
            == profile.resolve()
    except (KeyError, OSError):
        return False


def use_discovery(env: MutableMapping[str, str], discovery: str, peers: Sequence[str]) -> None:
    """How far DDS looks for peers (``--discovery``, ``--peers``), in ``env``: ``localhost``
    leaves the loopback default (:func:`hold_to_loopback`); ``subnet`` or any ``peers`` take
    the shipped network profile (config/fastdds_network.xml: UDP on every interface, no shared
    memory), unless the user named a profile of their own, with the SUBNET range (multicast
    discovery) and the peers as ROS_STATIC_PEERS (unicast discovery, where multicast does not
    pass)."""
    if discovery == 'localhost' and not peers:
        return
    network = dds_profile(NETWORK_DDS_PROFILE)
    own = env.get('FASTDDS_DEFAULT_PROFILES_FILE') and not _is_profile(env, dds_profile())
    if network is not None and not own:
        env['FASTDDS_DEFAULT_PROFILES_FILE'] = str(network)
    # rmw's LOCALHOST range adds Fast DDS's built-in transports; OFF ignores the static peers
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    if peers:
        env['ROS_STATIC_PEERS'] = ';'.join(peers)


def hold_to_loopback(env: MutableMapping[str, str]) -> None:
    """Keep DDS on loopback unless the user named a Fast DDS profile of their own: the shipped
    profile by default, and with it the SUBNET discovery range (rmw's LOCALHOST range would add
    Fast DDS's built-in transports, bound to every interface; the profile's allowlist already
    holds discovery to 127.0.0.1)."""
    profile = dds_profile()
    if profile is None:
        return
    if not env.get('FASTDDS_DEFAULT_PROFILES_FILE'):
        env['FASTDDS_DEFAULT_PROFILES_FILE'] = str(profile)
    if _is_profile(env, profile):
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'


def ros_environment(domain_id: int | None, log_dir: Path) -> dict[str, str]:
    """DDS held to loopback (unless the command was told otherwise: :func:`use_discovery`) on
    one domain, logs in the run folder. RMW_IMPLEMENTATION is kept: the command line refused
    any but rmw_fastrtps_cpp, the only one these wheels carry."""
    env = dict(os.environ)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('ROS_LOG_DIR', str(log_dir))
    hold_to_loopback(env)
    return env


def use_ros_environment(domain_id: int | None, log_dir: Path) -> dict[str, str]:
    """:func:`ros_environment`, also applied to this process (for the command's own node);
    returns it for the child processes."""
    env = ros_environment(domain_id, log_dir)
    # a graph starts: what the DDS of dead processes left in /dev/shm goes first
    clean_stale_shm()
    os.environ.update({k: env[k] for k in IN_PROCESS_KEYS if k in env})
    return env


class Supervisor:
    """A command's child node processes: start, watch, stop in order, report."""

    def __init__(self, out_dir: Path, env: dict[str, str], ros_args: Sequence[str] = (),
                 last: Sequence[str] = (RECORDER,),
                 first: Sequence[str] = TICK_SOURCES) -> None:
        self.out_dir = out_dir
        self.env = env
        self.ros_args = list(ros_args)
        self.last = tuple(last)
        self.first = tuple(first)
        self.children: dict[str, NodeProcess] = {}
        self.kinds: dict[str, str] = {}  # child name -> its node executable
        self.server: ForkServer | None = None
        self.said_problem = False
        self.executables: set[str] = set()  # children started from a node executable

    def preload(self) -> None:
        """Start the fork server now (it loads while the command builds its own nodes);
        ``start`` does so at the first node otherwise."""
        if self.server is None and forkserver.wanted(self.env):
            self.server = ForkServer(dies_with_this_process(dict(self.env)),
                                     self.out_dir / FORK_SERVER_LOG)

    def log(self, name: str) -> Path:
        return self.out_dir / f'{name}.log'

    def start(self, name: str, extra: Sequence[str] = (), args: Sequence[str] | None = None,
              command: Sequence[str] | None = None, node: str | None = None) -> NodeProcess:
        """Start node ``name``'s executable (``node``'s, when the child has a name of its own:
        ``fish1/plant_simulator``, logged in the vehicle's folder) with the command's ROS
        arguments (or ``args``) and ``extra`` (or exactly ``command``); its output goes to its
        log. A node is forked by the fork server (runtime/forkserver.py) unless ``command``
        is given or the server cannot; then its executable runs."""
        node = node or name
        forked = command is None
        if command is None:
            command = [*executable(node), *(self.ros_args if args is None else args), *extra]
        env = dies_with_this_process(dict(self.env))
        self.log(name).parent.mkdir(parents=True, exist_ok=True)
        self.kinds[name] = node
        with self.log(name).open('wb') as log_file:
            proc: NodeProcess | None = (self.fork(node, command, env, log_file.fileno())
                                        if forked else None)
            if proc is None:
                proc = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL,
                                        stdout=log_file, stderr=subprocess.STDOUT,
                                        process_group=0)
                if forked:
                    self.executables.add(name)
        self.children[name] = proc
        return proc

    def fork(self, node: str, command: Sequence[str], env: Mapping[str, str], log_fd: int
             ) -> ForkedNode | None:
        """The node forked by the fork server; None (said once) when the server cannot."""
        self.preload()
        if self.server is None:
            return None
        proc = self.server.start(node, command, env, log_fd)
        if proc is None and self.server.problem is None:
            print(f'[WARN] {self.server.refusal}: starting its executable instead',
                  file=sys.stderr)
        elif proc is None and not self.said_problem:
            self.said_problem = True
            print(f'[WARN] {self.server.problem}: starting node executables instead',
                  file=sys.stderr)
        return proc

    def exited(self) -> list[str]:
        """The children that have exited, in start order."""
        return [name for name, proc in self.children.items() if proc.poll() is not None]

    def problem(self, only: Callable[[str], bool] | None = None) -> str | None:
        """'<node> exited with code N (see its log)' for the first child that exited (of
        those whose name ``only`` takes)."""
        for name in self.exited():
            if only is None or only(name):
                proc = self.children[name]
                if isinstance(proc, ForkedNode) and proc.lost:
                    return (f'{name} exited, its code unknown: {proc.server.problem} (see '
                            f'{self.log(name)})')
                return f'{name} exited with code {proc.returncode} (see {self.log(name)})'
        return None

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> dict[str, int | None]:
        """SIGINT every node, wait for it, kill what does not stop (after SIGUSR1); returns
        the exit codes (None: killed). The ``first`` nodes stop before the others, the
        ``last`` ones after them."""
        codes: dict[str, int | None] = {}
        kind = self.kinds
        first = {k: v for k, v in self.children.items() if kind[k] in self.first}
        middle = {k: v for k, v in self.children.items()
                  if kind[k] not in self.first and kind[k] not in self.last}
        then = {k: v for k, v in self.children.items() if kind[k] in self.last}
        for group in (first, middle, then):
            if group is then and then and (first or middle):
                time.sleep(RECORDER_DRAIN_S)
            heard_by = time.monotonic() + LISTEN_WAIT_S
            for name, proc in group.items():
                while (proc.poll() is None and not self.listening(name, proc)
                       and time.monotonic() < heard_by):
                    time.sleep(0.02)  # a SIGINT now would be lost, or kill it
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
                    if stopped_by_signal(proc.pid):  # (SIGSTOP, a debugger): it cannot stop
                        proc.send_signal(signal.SIGCONT)  # until it runs again
            deadline = time.monotonic() + timeout_s
            for name, proc in group.items():
                try:
                    codes[name] = proc.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    # the node's faulthandler writes every thread's stack to its log first
                    proc.send_signal(signal.SIGUSR1)
                    time.sleep(STACK_DUMP_WAIT_S)
                    proc.kill()
                    proc.wait()
                    codes[name] = None
        if self.server is not None:
            self.server.close()
            self.server = None
        return codes

    def listening(self, name: str, proc: NodeProcess) -> bool:
        """Whether a SIGINT to child ``name`` now is heard: it does not ignore it, and a
        node executable started from its executable has its own handlers (a forked node has
        them from its first instruction)."""
        if signal_ignored(proc.pid, signal.SIGINT):
            return False
        return name not in self.executables or signal_caught(proc.pid, signal.SIGTERM)

    def unclean(self, codes: dict[str, int | None]) -> str | None:
        """The failure for nodes that did not exit 0 (None when all did)."""
        bad = {k: v for k, v in codes.items() if v != 0}
        if not bad:
            return None
        return 'nodes did not exit cleanly: ' + ', '.join(self.exit_note(k, v)
                                                         for k, v in bad.items())

    def exit_note(self, name: str, code: int | None) -> str:
        proc = self.children.get(name)
        if isinstance(proc, ForkedNode) and proc.lost:
            return f'{name}: its code unknown ({proc.server.problem})'
        if code is None:
            return f'{name} did not stop on SIGINT and was killed (its stacks: {self.log(name)})'
        return f'{name}={code}'

    def notes(self) -> list[str]:
        """:func:`teardown_notes` of the children."""
        return teardown_notes(self.out_dir, self.children)


def teardown_notes(out_dir: Path, names: Iterable[str]) -> list[str]:
    """A note for each node whose rclpy teardown hung and was cut short (its log has the
    stacks): the node had stopped, so the run is not failed for it."""
    notes = []
    for name in names:
        log = out_dir / f'{name}.log'
        if log.is_file() and TEARDOWN_HANG.search(log.read_text(errors='replace')):
            notes.append(f"{name}: rclpy's teardown hung after the node had stopped and was cut "
                         f'short (its stacks: {log})')
    return notes
