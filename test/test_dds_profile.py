"""What the project asks of Fast DDS beyond its transports (issue 25): type propagation off in
every shipped profile, a warning for a user's profile that leaves it on, and the shared memory
of dead processes cleaned by its lock files alone."""

import fcntl
import os
import subprocess
import time
from pathlib import Path

import pytest
from graph_helpers import REPO, ROBOSALMON, ros_env

from robosalmon_ros.runtime import dds

PROFILES = sorted((REPO / 'config').glob('fastdds*.xml'))


@pytest.mark.parametrize('profile', PROFILES, ids=lambda p: p.name)
def test_every_shipped_profile_turns_type_propagation_off(profile: Path) -> None:
    assert dds.type_propagation_problem({dds.PROFILE_ENV: str(profile)}) is None


@pytest.mark.graph
def test_a_profile_that_leaves_type_propagation_on_is_named(tmp_path: Path) -> None:
    own = tmp_path / 'own.xml'
    text = (REPO / 'config' / 'fastdds.xml').read_text()
    own.write_text(text.replace('<value>disabled</value>', '<value>enabled</value>'))
    problem = dds.type_propagation_problem({dds.PROFILE_ENV: str(own)})
    assert problem is not None and 'own.xml leaves Fast DDS type propagation on' in problem
    # (the property in another participant profile than the default one does not count)
    other = tmp_path / 'other.xml'
    other.write_text(text.replace('is_default_profile="true"', '').replace(
        '</profiles>', '<participant profile_name="plain" is_default_profile="true"/>'
        '</profiles>'))
    assert dds.type_propagation_problem({dds.PROFILE_ENV: str(other)}) is not None
    bad = tmp_path / 'bad.xml'
    bad.write_text('<dds>')
    assert 'cannot be read' in str(dds.type_propagation_problem({dds.PROFILE_ENV: str(bad)}))
    assert dds.type_propagation_problem({}) is None  # the shipped one will be used
    # a command that joins the graph says it once, and works on the user's profile all the same
    env = {**ros_env(tmp_path), dds.PROFILE_ENV: str(own)}
    done = subprocess.run([str(ROBOSALMON), 'topic', 'list', '--wait', '0.5'], env=env,
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stderr.count('robosalmon: WARN: ') == 1, done.stderr
    assert 'type propagation on' in done.stderr and 'Traceback' not in done.stderr


def _touch(path: Path, age_s: float) -> Path:
    path.write_bytes(b'x')
    then = time.time() - age_s
    os.utime(path, (then, then))
    return path


def test_stale_shared_memory_goes_by_its_locks_and_live_memory_stays(tmp_path: Path) -> None:
    old = dds.SHM_MIN_AGE_S + 60.0
    live_segment = 'fastdds_' + 'a' * 16
    dead_segment = 'fastdds_' + 'b' * 16
    young_segment = 'fastdds_' + 'c' * 16
    for name in (live_segment, dead_segment):
        _touch(tmp_path / name, old)
        _touch(tmp_path / f'{name}_el', old)
    _touch(tmp_path / young_segment, 0.0)
    _touch(tmp_path / f'{young_segment}_el', 0.0)  # a participant between create and lock
    # a port read by a live participant (its _sl held) and by a dead one (_el free): it stays
    for suffix in ('', '_el', '_sl'):
        _touch(tmp_path / f'fastdds_port7411{suffix}', old)
    _touch(tmp_path / 'sem.fastdds_port7411_mutex', old)
    for suffix in ('', '_el'):  # a port of dead readers only
        _touch(tmp_path / f'fastdds_port7413{suffix}', old)
    _touch(tmp_path / 'sem.fastdds_port7413_mutex', old)
    _touch(tmp_path / 'fastdds_port7415', old)  # only writers had it: a writer may live
    _touch(tmp_path / 'unrelated', old)
    holds = [(tmp_path / f'{live_segment}_el').open('ab'),
             (tmp_path / 'fastdds_port7411_sl').open('ab')]
    for held in holds:
        fcntl.flock(held, fcntl.LOCK_SH)
    try:
        cleaned = dds.clean_stale_shm(tmp_path)
        left = sorted(p.name for p in tmp_path.iterdir())
        assert left == sorted([
            live_segment, f'{live_segment}_el', young_segment, f'{young_segment}_el',
            'fastdds_port7411', 'fastdds_port7411_el', 'fastdds_port7411_sl',
            'sem.fastdds_port7411_mutex', 'fastdds_port7415', 'unrelated']), left
        assert (cleaned.removed, cleaned.segments_in_use, cleaned.ports_in_use) == (5, 2, 1)
    finally:
        for held in holds:
            held.close()
    # every lock free and old: nobody lives, the writers-only port and the rest go too
    _touch(tmp_path / f'{young_segment}_el', old)
    _touch(tmp_path / young_segment, old)
    cleaned = dds.clean_stale_shm(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['unrelated']
    assert dds.clean_stale_shm(tmp_path / 'missing') == dds.ShmCleaning(0, 0, 0)


def test_a_peer_is_one_hosts_unicast_address() -> None:
    """--peers refuses addresses that unicast discovery would send to many hosts or none (the
    limited broadcast, the unspecified and multicast addresses, a local subnet's broadcast);
    a host's own address on that subnet and loopback are peers."""
    import ipaddress

    local = [ipaddress.IPv4Network('192.0.2.0/24'), ipaddress.IPv4Network('10.1.0.0/16'),
             ipaddress.IPv4Network('198.51.100.4/31')]
    for address, says in (('255.255.255.255', 'limited broadcast'),
                          ('0.0.0.0', 'unspecified'), ('239.255.0.1', 'multicast'),
                          ('224.0.0.1', 'multicast'),
                          ('192.0.2.255', 'broadcast address of the local network 192.0.2.0/24'),
                          ('10.1.255.255', 'local network 10.1.0.0/16')):
        problem = dds.peer_address_problem(address, local)
        assert problem is not None and says in problem, (address, problem)
    for address in ('192.0.2.7', '10.1.2.255', '198.51.100.5', '127.0.0.1', '10.2.255.255'):
        assert dds.peer_address_problem(address, local) is None, address
    # this host's own interfaces: loopback at least, its broadcast refused
    networks = dds.local_ipv4_networks()
    assert ipaddress.IPv4Network('127.0.0.0/8') in networks
    assert 'broadcast' in (dds.peer_address_problem('127.255.255.255') or '')
