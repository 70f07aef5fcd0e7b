"""DDS stays on loopback by default: no socket of a running graph is bound beyond 127.0.0.1
(issue 13), and no process of it runs Fast DDS's type lookup (issue 25). Sockets are read
from /proc (the inodes of each process's descriptors against /proc/net/{udp,tcp}{,6}); a
multicast group a socket binds must be joined on lo only."""

import ipaddress
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from graph_helpers import BIN, REPO, node_processes, ros_env

from robosalmon_ros.runtime.dds import type_lookup_threads

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'


def _address(hex_addr: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    raw = bytes.fromhex(hex_addr)
    if len(raw) == 4:
        return ipaddress.IPv4Address(raw[::-1])
    # /proc/net/*6 writes four little-endian 32-bit words
    return ipaddress.IPv6Address(b''.join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))


def bound_addresses(pid: int) -> list[str]:
    """'ip:port' of every UDP and TCP socket the process holds."""
    inodes = set()
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[8:-1])
    out = []
    for table in ('udp', 'udp6', 'tcp', 'tcp6'):
        path = Path(f'/proc/{pid}/net/{table}')
        if not path.is_file():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                addr, port = fields[1].split(':')
                out.append(f'{_address(addr)}:{int(port, 16)}')
    return out


def groups_off_loopback() -> set[str]:
    """Multicast groups joined on an interface other than lo (from /proc/net/igmp)."""
    groups: set[str] = set()
    device = ''
    for line in Path('/proc/net/igmp').read_text().splitlines()[1:]:
        if not line.startswith('\t'):
            device = line.split()[1]
        elif device != 'lo':
            groups.add(str(ipaddress.IPv4Address(bytes.fromhex(line.split()[0])[::-1])))
    return groups


def beyond_loopback(pid: int) -> list[str]:
    wrong = []
    off_lo = groups_off_loopback()
    for entry in bound_addresses(pid):
        ip = ipaddress.ip_address(entry.rsplit(':', 1)[0])
        if ip.is_loopback:
            continue
        if ip.is_multicast and str(ip) not in off_lo:
            continue  # a group joined on lo only
        wrong.append(entry)
    return wrong


def until_bound(pids: tuple[int, ...], proc: subprocess.Popen[bytes],
                timeout_s: float) -> dict[int, list[str]]:
    """The sockets each of ``pids`` has bound, polled until every one has some (or ``proc``
    ended, or the time-out)."""
    deadline = time.monotonic() + timeout_s
    while True:
        checked = {pid: bound_addresses(pid) for pid in pids}
        if all(checked.values()) or proc.poll() is not None or time.monotonic() > deadline:
            return checked
        time.sleep(0.5)


def test_a_running_mission_binds_nothing_beyond_loopback(tmp_path: Path) -> None:
    mission = tmp_path / 'mission.yaml'
    mission.write_text('duration_s: 600.0\nwaypoints: [{north_m: 50.0, east_m: 0.0}]\n')
    env = ros_env(tmp_path)
    # as the issue found it: the user's LOCALHOST range and no profile of their own
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)
    proc = subprocess.Popen([str(ROBOSALMON), 'mission', str(mission), '--out',
                             str(tmp_path / 'out')], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90.0
        nodes: list[int] = []
        while time.monotonic() < deadline:
            nodes = node_processes(proc.pid)
            if len(nodes) >= 6 and (tmp_path / 'out' / 'bag').exists():
                break
            time.sleep(0.5)
        assert len(nodes) >= 6, nodes
        # each holds DDS sockets (the check sees them) once its start-up is through: polled,
        # a loaded host's start-up takes seconds
        until_bound((proc.pid, *nodes), proc, 60.0)
        time.sleep(2.0)  # discovery under way, the graph running: every socket it opens
        checked = {pid: bound_addresses(pid) for pid in (proc.pid, *nodes)}
        assert proc.poll() is None
        assert all(checked.values()), checked
        wrong = {pid: beyond_loopback(pid) for pid in checked}
        assert not any(wrong.values()), wrong
        # and no process of it runs Fast DDS's type lookup (its threads crashed nodes)
        lookup = {pid: type_lookup_threads(pid) for pid in checked}
        assert not any(lookup.values()), lookup
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)


def test_a_node_started_by_hand_binds_nothing_beyond_loopback(tmp_path: Path) -> None:
    env = ros_env(tmp_path)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)
    proc = subprocess.Popen([str(BIN / 'tail_servo_driver')], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        assert until_bound((proc.pid,), proc, 60.0)[proc.pid]
        time.sleep(1.0)  # (any socket it opens after its first)
        assert proc.poll() is None
        assert beyond_loopback(proc.pid) == []
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    assert proc.returncode == 0
