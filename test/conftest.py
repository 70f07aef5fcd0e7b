"""Shared pytest set-up: one ROS domain per pytest-xdist worker (no cross-talk between workers)."""

import os

# gw0 -> 40, gw1 -> 41, ...; 40 without xdist. Set before any test calls rclpy.init().
# ROBOSALMON_TEST_DOMAIN_BASE moves the block, so two pytest runs on one machine never share a
# domain.
_worker = os.environ.get('PYTEST_XDIST_WORKER', '')
_base = int(os.environ.get('ROBOSALMON_TEST_DOMAIN_BASE', '40'))
os.environ['ROS_DOMAIN_ID'] = str(_base + (int(_worker[2:]) if _worker.startswith('gw') else 0))
