"""Two hosts on one machine for the network tests: two Linux network namespaces (the vehicle
computer and the shore laptop) joined by a veth pair, so that every DDS packet between the two
halves of a graph crosses a real link whose counters can be read and which can be cut.

Processes run in a host with ``ip netns exec`` (:meth:`TwoHosts.exec_prefix`) and the Fast DDS
profile for two hosts, config/fastdds_network.xml (:meth:`TwoHosts.env`): UDPv4 only, as shared
memory (/dev/shm is the same in both namespaces) would carry the samples past the link.

Needs root and iproute2 (:func:`netns_available` says why not). Findings behind the choices:
SUBNET discovery (multicast 239.255.0.1) works over the veth with no route added (Fast DDS
sends multicast out of each interface itself); a process must start only once the link is
RUNNING, as Fast DDS reads the interfaces once, at start-up, and one started before that stays on
loopback for life (:func:`two_hosts` and :meth:`TwoHosts.set_link` wait for it)."""

import contextlib
import os
import re
import signal
import subprocess
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from shutil import which
from typing import Literal

REPO = Path(__file__).resolve().parent.parent
NETWORK_PROFILE = REPO / 'config' / 'fastdds_network.xml'

Host = Literal['vehicle', 'shore']
Discovery = Literal['SUBNET', 'LOCALHOST', 'OFF', 'SYSTEM_DEFAULT']
HOSTS: tuple[Host, Host] = ('vehicle', 'shore')

# RFC 5737 documentation range (TEST-NET-2): never routed, so nothing here can reach a real host
ADDRESSES: tuple[str, str] = ('198.51.100.1', '198.51.100.2')
PREFIX_LEN = 24
# both veth ends live only inside their namespace, so the names never clash between runs
VETHS: tuple[str, str] = ('veth_vehicle', 'veth_shore')
LINK_TIMEOUT_S = 5.0  # for a veth end to become RUNNING (the kernel's linkwatch takes ~1 s)
COMMAND_TIMEOUT_S = 10.0  # for one `ip` command
# environment variables that would steer a process away from the profile's discovery
FOREIGN_KEYS = ('RMW_IMPLEMENTATION', 'ROS_LOCALHOST_ONLY', 'ROS_DISCOVERY_SERVER',
                'ROS_SUPER_CLIENT', 'RMW_FASTRTPS_USE_QOS_FROM_XML')

_used = 0  # two_hosts() calls in this process: part of the names, so calls never clash
_live: set[str] = set()  # namespaces of this process's two_hosts() still open (nesting)


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """One `ip` command; raises RuntimeError with its stderr when it fails and ``check``."""
    done = subprocess.run(['ip', *args], capture_output=True, text=True,
                          timeout=COMMAND_TIMEOUT_S, check=False)
    if check and done.returncode != 0:
        raise RuntimeError(f'ip {" ".join(args)}: {done.stderr.strip() or done.returncode}')
    return done


def netns_available() -> str | None:
    """None when this process can make the two hosts, else the reason (not root, no `ip`, or
    creating a probe namespace with a veth pair in it fails, e.g. in a container without
    CAP_NET_ADMIN/CAP_SYS_ADMIN). Tries for real: creates and deletes the probe."""
    if os.geteuid() != 0:
        return 'network namespaces need root'
    if which('ip') is None:
        return 'no `ip` binary (iproute2)'
    probe = f'rsprobe_{os.getpid()}'
    try:
        made = _ip('netns', 'add', probe, check=False)
        if made.returncode != 0:
            return f'`ip netns add` fails: {made.stderr.strip()}'
        pair = _ip('link', 'add', 'probe_a', 'netns', probe, 'type', 'veth', 'peer', 'name',
                   'probe_b', 'netns', probe, check=False)
        if pair.returncode != 0:
            return f'no veth pair in a namespace: {pair.stderr.strip()}'
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f'`ip` fails: {exc}'
    finally:
        with contextlib.suppress(OSError, subprocess.TimeoutExpired):
            _ip('netns', 'del', probe, check=False)
    return None


@dataclass(frozen=True)
class TwoHosts:
    """The two namespaces (vehicle, shore), their veth ends and addresses, in HOSTS order."""

    namespaces: tuple[str, str]
    veths: tuple[str, str] = VETHS
    addresses: tuple[str, str] = ADDRESSES

    def _index(self, host: Host) -> int:
        return HOSTS.index(host)

    def namespace(self, host: Host) -> str:
        return self.namespaces[self._index(host)]

    def veth(self, host: Host) -> str:
        return self.veths[self._index(host)]

    def address(self, host: Host) -> str:
        return self.addresses[self._index(host)]

    def peer(self, host: Host) -> Host:
        """The other host."""
        return HOSTS[1 - self._index(host)]

    def exec_prefix(self, host: Host) -> list[str]:
        """The command prefix that runs a program in ``host``: ['ip', 'netns', 'exec', ns]."""
        return ['ip', 'netns', 'exec', self.namespace(host)]

    def packets(self, host: Host) -> tuple[int, int]:
        """(tx, rx) packet counters of ``host``'s veth end since it was made (all traffic on
        the link: DDS, and the kernel's own few IPv6/IGMP packets)."""
        stats = f'/sys/class/net/{self.veth(host)}/statistics'
        done = subprocess.run([*self.exec_prefix(host), 'cat', f'{stats}/tx_packets',
                               f'{stats}/rx_packets'], capture_output=True, text=True,
                              timeout=COMMAND_TIMEOUT_S, check=True)
        tx, rx = done.stdout.split()
        return int(tx), int(rx)

    def running(self, host: Host) -> bool:
        """Whether ``host``'s veth end is RUNNING (operstate up: carrier on both ends)."""
        state = _ip('netns', 'exec', self.namespace(host), 'cat',
                    f'/sys/class/net/{self.veth(host)}/operstate').stdout.strip()
        return state == 'up'

    def set_link(self, up: bool, host: Host = 'vehicle') -> None:
        """Bring ``host``'s veth end down (the link is cut both ways at once) or up again;
        up returns once both ends are RUNNING (within LINK_TIMEOUT_S, else RuntimeError)."""
        _ip('-n', self.namespace(host), 'link', 'set', self.veth(host), 'up' if up else 'down')
        if up:
            self.wait_running()

    def wait_running(self, timeout_s: float = LINK_TIMEOUT_S) -> None:
        """Wait until both veth ends are RUNNING: Fast DDS ignores an interface that is not
        when a participant starts (and keeps ignoring it), and the link carries nothing."""
        deadline = time.monotonic() + timeout_s
        while not all(self.running(host) for host in HOSTS):
            if time.monotonic() > deadline:
                raise RuntimeError(f'veth of {self.namespaces} not RUNNING after {timeout_s} s')
            time.sleep(0.02)

    def cut(self, seconds: float, host: Host = 'vehicle') -> tuple[float, float]:
        """Cut the link for ``seconds`` (s) at ``host``'s end, then restore it (until both
        ends are RUNNING again); returns the span (monotonic s) it was surely down: from when
        the cut was done to when the restoring began."""
        self.set_link(False, host)
        down_at = time.monotonic()
        time.sleep(seconds)
        restoring_at = time.monotonic()
        self.set_link(True, host)
        return down_at, restoring_at

    def env(self, host: Host, base_env: Mapping[str, str] | None = None,
            discovery: Discovery = 'SUBNET', peers: Sequence[str] = ()) -> dict[str, str]:
        """The environment of a DDS process in ``host``: ``base_env`` (default os.environ)
        with the two-host Fast DDS profile, ROS_AUTOMATIC_DISCOVERY_RANGE=``discovery`` and
        ROS_STATIC_PEERS=``peers`` (';'-joined; unset when empty). Variables that would
        override the profile's discovery (FOREIGN_KEYS) are removed.

        SUBNET alone discovers over multicast (239.255.0.1, no route needed). ``peers`` adds
        unicast announcements to those addresses, on top of multicast: what a LAN that drops
        multicast needs, on one host at least (``(self.address(self.peer(host)),)``).
        rmw_fastrtps ignores ROS_STATIC_PEERS with OFF (no discovery at all then)."""
        env = dict(os.environ if base_env is None else base_env)
        for key in FOREIGN_KEYS:
            env.pop(key, None)
        env['FASTDDS_DEFAULT_PROFILES_FILE'] = str(NETWORK_PROFILE)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery
        if peers:
            env['ROS_STATIC_PEERS'] = ';'.join(peers)
        else:
            env.pop('ROS_STATIC_PEERS', None)
        return env


def _names(prefix: str, pid: int, n: int) -> tuple[str, str]:
    return f'{prefix}v_{pid}_{n}', f'{prefix}s_{pid}_{n}'


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _end_processes(namespace: str, timeout_s: float = 3.0) -> None:
    """End the processes still running in ``namespace`` (all started by the tests that made
    it): SIGTERM, then SIGKILL after ``timeout_s`` (s). A namespace with a process in it
    outlives `ip netns del`, and so would its veth."""
    done = _ip('netns', 'pids', namespace, check=False)
    pids = [int(p) for p in done.stdout.split() if p.isdigit()]
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
        deadline = time.monotonic() + timeout_s
        while (pids := [p for p in pids if _alive(p)]) and time.monotonic() < deadline:
            time.sleep(0.05)
        if not pids:
            return


def _delete(namespace: str) -> None:
    """Remove ``namespace``, its processes and its veth end (the peer end goes with it)."""
    if not Path('/run/netns', namespace).exists():
        return
    _end_processes(namespace)
    for veth in VETHS:
        _ip('-n', namespace, 'link', 'del', veth, check=False)
    _ip('netns', 'del', namespace, check=False)


def remove_stale(prefix: str) -> list[str]:
    """Delete the namespaces of ``prefix`` left by a run that was killed (its pid is gone, or
    is ours, reused, and not one of our open two_hosts()); returns their names. Those of
    another live process (a parallel pytest worker) are kept."""
    pattern = re.compile(rf'{re.escape(prefix)}[vs]_(\d+)_\d+')
    listing = _ip('netns', 'list', check=False).stdout.split('\n')
    stale = []
    for line in listing:
        name = line.split(' ', 1)[0]
        match = pattern.fullmatch(name)
        if match is None:
            continue
        pid = int(match.group(1))
        if (pid == os.getpid() and name not in _live) or not _alive(pid):
            stale.append(name)
    for name in stale:
        _delete(name)
    return stale


@contextlib.contextmanager
def two_hosts(prefix: str = 'rs', addresses: tuple[str, str] = ADDRESSES
              ) -> Iterator[TwoHosts]:
    """Two namespaces ``{prefix}v_<pid>_<n>`` (vehicle) and ``{prefix}s_<pid>_<n>`` (shore)
    joined by a veth pair, ``addresses`` /24 on the two ends, lo up in both, both ends RUNNING;
    no route is added (none is needed: see the module's docstring). Namespaces of ``prefix``
    left by a killed run are deleted first. On exit, even on an exception, the processes still
    in the two namespaces are ended and the links and namespaces removed."""
    global _used
    if not re.fullmatch(r'[a-z][a-z0-9]{0,7}', prefix):
        raise ValueError(f'prefix {prefix!r}: 1 to 8 lowercase letters and digits')
    remove_stale(prefix)
    names = _names(prefix, os.getpid(), _used)
    _used += 1
    hosts = TwoHosts(namespaces=names, addresses=addresses)
    try:
        for name in names:
            _ip('netns', 'add', name)
            _live.add(name)
        _ip('link', 'add', VETHS[0], 'netns', names[0], 'type', 'veth', 'peer', 'name',
            VETHS[1], 'netns', names[1])
        for host in HOSTS:
            ns, veth = hosts.namespace(host), hosts.veth(host)
            _ip('-n', ns, 'addr', 'add', f'{hosts.address(host)}/{PREFIX_LEN}', 'dev', veth)
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'link', 'set', veth, 'up')
        hosts.wait_running()
        yield hosts
    finally:
        for name in names:
            _delete(name)
            _live.discard(name)
