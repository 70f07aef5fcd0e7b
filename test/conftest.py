"""Shared pytest set-up: a ROS domain of its own for each pytest process (no cross-talk between
xdist workers, nor with another pytest run or a mission someone runs on this machine)."""

import fcntl
import os

import pytest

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


# The README's groups run for a minute or two each: started first (xdist hands the front of
# the list out in one batch per worker, the rest as workers come free), the short tests fill
# the other worker around them, and no group can be what one worker still runs at the end.
LONG_FIRST = ('test_readme.py::test_every_readme_line_runs_as_shown[',)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: not any(part in item.nodeid for part in LONG_FIRST))
