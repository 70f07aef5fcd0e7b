"""Shared pytest set-up: a ROS domain of its own for each pytest process (no cross-talk between
xdist workers, nor with another pytest run or a mission someone runs on this machine), the
tiers of the suite, and what runs first.

Tiers (markers registered in pyproject.toml): a test that starts a node process (a node
executable, or a ``robosalmon`` command that starts or joins the graph) is marked ``graph``;
one that starts a Dask cluster, ``cluster``; ``smoke`` is the one graph test of the quick
tier. ``make test-quick`` runs ``not graph and not cluster or smoke`` with
ROBOSALMON_TEST_TIER=quick, and there any other test that starts a node process fails, naming
what it started: the tier cannot quietly grow slow.
"""

import fcntl
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from robosalmon_ros.runtime.forkserver import ForkServer

# gw0 starts its search at 40, gw1 at 41, ...; 40 without xdist. ROBOSALMON_TEST_DOMAIN_BASE
# moves the start. A domain is taken with an exclusive lock on a file that this process holds
# until it exits, so two pytest runs at once (a clean-clone check beside a local run) never
# share one: the second run's workers go on to the next free domain. Set before any test calls
# rclpy.init().
_worker = os.environ.get('PYTEST_XDIST_WORKER', '')
_first = (int(os.environ.get('ROBOSALMON_TEST_DOMAIN_BASE', '40'))
          + (int(_worker[2:]) if _worker.startswith('gw') else 0))
_DOMAIN_LOCK = None
for _domain in [*range(_first, 230, 8), *range(_first % 8 + 8, _first, 8)]:
    _lock = open(f'/tmp/robosalmon_test_domain_{_domain}.lock', 'w')  # noqa: SIM115 (held)
    try:
        fcntl.flock(_lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        _lock.close()
        continue
    _DOMAIN_LOCK = _lock  # kept open: the lock lasts as long as this process
    os.environ['ROS_DOMAIN_ID'] = str(_domain)
    break
else:
    raise RuntimeError('no free ROS domain for the tests in 8..229 (all locked)')


# The README's groups run for a minute or two each, and the two-host tests most of one:
# started first (xdist hands the front of the list out in one batch per worker, the rest as
# workers come free), the short tests fill the other worker around them, and no long test can
# be what one worker still runs at the end.
LONG_FIRST = ('test_readme.py::test_every_readme_line_runs_as_shown[', 'test_two_hosts.py::')


def pytest_sessionstart(session: pytest.Session) -> None:
    """The DDS of processes killed by earlier runs left their shared memory in /dev/shm (about
    1,200 entries on a machine that ran the suite for weeks): the session's first process
    removes what no live process holds, as a mission does."""
    if not os.environ.get('PYTEST_XDIST_WORKER'):
        from robosalmon_ros.runtime.dds import clean_stale_shm

        clean_stale_shm()


# tests that start busy loops of their own (a loaded machine on purpose) run one after another
# on one worker, so that they load neither each other nor the other worker's tests
LOAD_GROUP = 'load'


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: not any(part in item.nodeid for part in LONG_FIRST))
    share_module_fixtures(items)
    for item in items:
        if item.get_closest_marker('load') is not None:
            item.add_marker(pytest.mark.xdist_group(LOAD_GROUP), append=False)


def share_module_fixtures(items: list[pytest.Item]) -> None:
    """The tests that share a module-scoped fixture of their module (a mission's bags, a Dask
    cluster, a running live view) run on one xdist worker (``--dist loadgroup``), so that the
    fixture is built once in the run, not once per worker that gets one of its tests. Tests
    linked through any such fixture form one group."""
    parent: dict[str, str] = {}

    def root(key: str) -> str:
        while parent.setdefault(key, key) != key:
            key = parent[key]
        return key

    shared: dict[int, list[str]] = {}
    for index, item in enumerate(items):
        info = getattr(item, '_fixtureinfo', None)
        module = getattr(item, 'module', None)
        if info is None or module is None:
            continue
        keys = [f'{module.__name__}:{name}' for name, defs in info.name2fixturedefs.items()
                if defs and defs[-1].scope in ('module', 'package', 'session')
                and getattr(defs[-1].func, '__module__', None) == module.__name__]
        for key in keys[1:]:
            parent[root(key)] = root(keys[0])
        if keys:
            shared[index] = keys
    for index, keys in shared.items():
        items[index].add_marker(pytest.mark.xdist_group(root(keys[0])))


# what starts a node process: a node executable, or a command that starts or joins the graph
NODE_EXECUTABLES = ('plant_simulator', 'current_disturbance', 'los_guidance',
                    'heading_controller', 'tail_servo_driver', 'hardware_bridge',
                    'mcap_recorder', 'mcap_replayer', 'foxglove_bridge', 'world_clock')
GRAPH_COMMANDS = ('mission', 'vehicle', 'record', 'replay', 'replay-check', 'param', 'start',
                  'waypoints', 'topic')


def starts_a_node(args: object) -> str | None:
    """What a subprocess command line starts that is a node process (None: nothing)."""
    words = args.split() if isinstance(args, str) else [str(a) for a in args]  # type: ignore[attr-defined]
    for i, word in enumerate(words):
        name = Path(word).name
        if name in NODE_EXECUTABLES or name.startswith('robosalmon_ros.nodes'):
            return name
        if name == 'robosalmon' and i + 1 < len(words) and words[i + 1] in GRAPH_COMMANDS:
            return f'robosalmon {words[i + 1]}'
        if name == 'dask' and i + 1 < len(words) and words[i + 1] in ('scheduler', 'worker'):
            return f'dask {words[i + 1]}'
    return None


@pytest.fixture(autouse=True)
def _quick_tier_starts_no_node(request: pytest.FixtureRequest,
                               monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """In the quick tier, a test not marked graph, cluster or smoke that starts a node process
    (or a Dask scheduler or worker) fails."""
    marked = {m.name for m in request.node.iter_markers()} & {'graph', 'cluster', 'smoke'}
    if os.environ.get('ROBOSALMON_TEST_TIER') != 'quick' or marked:
        yield
        return
    original = subprocess.Popen.__init__

    def guarded(self: subprocess.Popen[bytes], args: object, *rest: object,
                **kwargs: object) -> None:
        started = starts_a_node(args)
        if started:
            pytest.fail(f'{request.node.nodeid} starts a node process ({started}): mark it '
                        'graph (or cluster), or start none', pytrace=False)
        original(self, args, *rest, **kwargs)  # type: ignore[arg-type]

    def refused(*_args: object, **_kwargs: object) -> None:
        pytest.fail(f'{request.node.nodeid} starts a node process (forked): mark it graph, '
                    'or start none', pytrace=False)

    monkeypatch.setattr(subprocess.Popen, '__init__', guarded)
    monkeypatch.setattr(ForkServer, 'start', refused)
    yield
