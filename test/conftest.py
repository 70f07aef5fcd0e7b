"""Shared pytest set-up: one ROS domain per pytest-xdist worker (no cross-talk between workers)."""

import os

# gw0 -> 40, gw1 -> 41, ...; 40 without xdist. Set before any test calls rclpy.init().
_worker = os.environ.get('PYTEST_XDIST_WORKER', '')
os.environ['ROS_DOMAIN_ID'] = str(40 + (int(_worker[2:]) if _worker.startswith('gw') else 0))
