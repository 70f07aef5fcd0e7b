"""What the project asks of Fast DDS beyond its profiles: type propagation off, no stale
shared memory left behind by processes that died, and unicast peers that are one host each
(no rclpy here: a command checks them before it loads ROS).

Type propagation (the XTypes type lookup service) runs two threads in every participant,
``dds.tls.request`` and ``dds.tls.replies``. In the wheels' libfastdds 3.2 the reply thread
crashed node processes (SIGSEGV) at start-up and mid-run. Every type of this graph is known to
both ends of every topic, so nothing needs looking up: the shipped profiles
(``config/fastdds*.xml``) turn it off with the participant property
``fastdds.type_propagation = disabled``. A profile of the user's own is used as it is, with a
warning when it leaves type propagation on.

Shared memory: a participant of the SHM transport keeps a segment of its own in /dev/shm
(``fastdds_<16 hex>``, with the lock file ``fastdds_<id>_el`` it holds while it lives) and
opens the port segments of the participants it talks to (``fastdds_port<N>``, lock files
``_el``/``_sl``, mutex ``sem.fastdds_port<N>_mutex``), shared by every live participant on
that port. A process that dies without closing them (SIGKILL, a crash) leaves them behind,
for good. Liveness comes from the lock alone, never from a name: an entry is stale when nobody
holds its lock file, as ``fastdds shm clean`` decides (without the psutil it needs).
"""

import contextlib
import fcntl
import ipaddress
import os
import re
import socket
import struct
import time
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

PROFILE_ENV = 'FASTDDS_DEFAULT_PROFILES_FILE'
TYPE_PROPAGATION = 'fastdds.type_propagation'
# the thread names of the type lookup service (Linux: /proc/PID/task/*/comm)
TYPE_LOOKUP_THREAD_PREFIX = 'dds.tls'
SHM_DIR = Path('/dev/shm')
# a lock file younger than this is left alone even when unlocked: its participant may be
# between creating it and locking it
SHM_MIN_AGE_S = 10.0
_SEGMENT_LOCK = re.compile(r'^fastdds_[0-9a-z]{16}_el$')
_PORT_LOCK = re.compile(r'^fastdds_port\d{1,5}_(el|sl)$')
# what is left once every lock is free: ports only writers had open, their mutexes, segments
# whose lock file went first
_LEFTOVER = re.compile(
    r'^(fastdds_port\d{1,5}|sem\.fastdds_port\d{1,5}_mutex|fastdds_[0-9a-z]{16})$')


def _local(element: ET.Element) -> str:
    """An element's tag without its XML namespace (profiles may or may not declare one)."""
    return element.tag.rsplit('}', 1)[-1]


def _child_text(element: ET.Element, name: str) -> str:
    for child in element:
        if _local(child) == name:
            return (child.text or '').strip()
    return ''


def type_propagation_problem(env: Mapping[str, str]) -> str | None:
    """Why the Fast DDS profile that ``env`` names leaves type propagation on (None: it turns
    it off, or no profile is named and the shipped one will be used)."""
    name = env.get(PROFILE_ENV, '')
    if not name:
        return None
    try:
        root = ET.parse(name).getroot()
    except (OSError, ET.ParseError) as exc:
        return f'{PROFILE_ENV}={name} cannot be read ({exc}): type propagation stays on'
    participants = [e for e in root.iter() if _local(e) == 'participant']
    default = [p for p in participants if p.get('is_default_profile') == 'true']
    for participant in default or participants:
        for prop in participant.iter():
            if _local(prop) == 'property' and _child_text(prop, 'name') == TYPE_PROPAGATION \
                    and _child_text(prop, 'value') == 'disabled':
                return None
    return (f'{PROFILE_ENV}={name} leaves Fast DDS type propagation on (its type lookup '
            f'threads have crashed nodes): add the participant property {TYPE_PROPAGATION} '
            '= disabled, as config/fastdds.xml has it')


def type_lookup_threads(pid: int) -> list[str]:
    """The names of process ``pid``'s threads of the type lookup service (empty: none, or the
    process is gone)."""
    names = []
    with contextlib.suppress(OSError):
        for task in Path(f'/proc/{pid}/task').iterdir():
            with contextlib.suppress(OSError):
                name = (task / 'comm').read_text().strip()
                if name.startswith(TYPE_LOOKUP_THREAD_PREFIX):
                    names.append(name)
    return names


@dataclass(frozen=True)
class ShmCleaning:
    """What :func:`clean_stale_shm` found: entries removed, and segments and ports in use."""

    removed: int
    segments_in_use: int
    ports_in_use: int


def _locked(path: Path) -> bool | None:
    """Whether somebody holds the lock file ``path`` (None: it cannot be opened)."""
    try:
        with path.open('ab') as lock:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return None
    return False


def _remove(*paths: Path) -> int:
    removed = 0
    for path in paths:
        with contextlib.suppress(FileNotFoundError, PermissionError, IsADirectoryError):
            path.unlink()
            removed += 1
    return removed


def _old(path: Path, now_s: float) -> bool:
    """``path`` is old enough to be past any participant's start-up."""
    try:
        return now_s - path.stat().st_mtime >= SHM_MIN_AGE_S
    except OSError:
        return False


def _stale(lock: Path, now_s: float) -> bool:
    """Nobody holds ``lock`` and it is old enough to be past any start-up."""
    return _old(lock, now_s) and _locked(lock) is False


def clean_stale_shm(directory: Path = SHM_DIR) -> ShmCleaning:
    """Remove the Fast DDS shared-memory entries of processes that are gone: a segment whose
    lock file nobody holds, a port none of whose lock files (``_el``, ``_sl``) anybody holds.
    A port that has no lock file (only writers had it open) cannot tell whether a writer
    lives: it goes only when no participant of the machine lives at all (every segment's lock
    is free), as do the leftovers of a half-finished clean-up. Never raises; what cannot be
    removed (another user's) is left."""
    try:
        names = set(os.listdir(directory))
    except OSError:
        return ShmCleaning(0, 0, 0)
    now_s = time.time()
    removed = segments = 0
    port_locks: dict[str, list[Path]] = {}
    for name in sorted(names):
        if _SEGMENT_LOCK.match(name):
            lock = directory / name
            if _stale(lock, now_s):
                removed += _remove(directory / name[:-3], lock)
            else:
                segments += 1
        elif _PORT_LOCK.match(name):
            port_locks.setdefault(name[:-3], []).append(directory / name)
    ports = 0
    for port, locks in port_locks.items():
        if all(_stale(lock, now_s) for lock in locks):
            removed += _remove(directory / port, *locks, directory / f'sem.{port}_mutex')
        else:
            ports += 1
    if segments == 0 and ports == 0:
        for name in sorted(names):
            path = directory / name
            if _LEFTOVER.match(name) and path.exists() and _old(path, now_s):
                removed += _remove(path)
    return ShmCleaning(removed, segments, ports)


# ioctl requests of <linux/sockios.h>: an interface's IPv4 address and netmask
_SIOCGIFADDR = 0x8915
_SIOCGIFNETMASK = 0x891B


def local_ipv4_networks() -> list[ipaddress.IPv4Network]:
    """The IPv4 networks of this host's interfaces (Linux; empty where it cannot tell)."""
    networks = []
    try:
        names = [name for _, name in socket.if_nameindex()]
    except OSError:
        return []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        for name in names:
            request = struct.pack('256s', name.encode()[:15])
            try:
                address = fcntl.ioctl(probe.fileno(), _SIOCGIFADDR, request)[20:24]
                mask = fcntl.ioctl(probe.fileno(), _SIOCGIFNETMASK, request)[20:24]
            except OSError:  # no IPv4 address on it
                continue
            networks.append(ipaddress.IPv4Network(
                f'{socket.inet_ntoa(address)}/{socket.inet_ntoa(mask)}', strict=False))
    return networks


def peer_address_problem(address: str,
                         networks: Sequence[ipaddress.IPv4Network] | None = None) -> str | None:
    """Why DDS must not take ``address`` (IPv4, dotted) as a unicast peer, or None: unicast
    discovery sent to a broadcast, the unspecified or a multicast address reaches every host
    of a network, or none. ``networks``: this host's (:func:`local_ipv4_networks`)."""
    ip = ipaddress.IPv4Address(address)
    if ip == ipaddress.IPv4Address('255.255.255.255'):
        return 'the limited broadcast address'
    if ip.is_unspecified:
        return 'the unspecified address'
    if ip.is_multicast:
        return 'a multicast address'
    for network in local_ipv4_networks() if networks is None else networks:
        if network.prefixlen < 31 and ip == network.broadcast_address:
            return f'the broadcast address of the local network {network}'
    return None
