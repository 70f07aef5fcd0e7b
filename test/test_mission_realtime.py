"""`robosalmon mission --realtime` (issue 17): the graph on the wall clock, with the live view.
Its own module: a second graph in this worker's domain must not run beside test_live_view's."""

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from foxglove_client import FoxgloveClient, free_port
from graph_helpers import REPO, ros_env

from robosalmon_ros.interface import topics

pytestmark = pytest.mark.graph  # (test/conftest.py: the tiers)

ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'


def name(topic: object) -> str:
    return topics.qualified('/robosalmon', topic.name)  # type: ignore[attr-defined]


def test_mission_realtime_runs_on_the_wall_clock_with_the_live_view(tmp_path: Path) -> None:
    scenario = tmp_path / 'straight.yaml'
    # long enough for a live view that a loaded host starts late to see the run
    scenario.write_text(yaml.safe_dump({'duration_s': 10.0, 'controller': {'type': 'none'}}))
    port = free_port()
    began = time.monotonic()
    proc = subprocess.Popen(
        [str(ROBOSALMON), 'mission', str(scenario), '--realtime', '--out', str(tmp_path / 'run'),
         '--domain-id', os.environ['ROS_DOMAIN_ID'], '--foxglove', '--foxglove-port', str(port)],
        env=ros_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with FoxgloveClient(f'ws://127.0.0.1:{port}', connect_timeout_s=60) as client:
            tf = name(topics.TRANSFORMS)
            client.until(lambda: tf in client.channels, 30, 'the transforms channel')
            client.subscribe(tf)
            client.until(lambda: client.received(tf), 30, 'a transform')
            first = client.decode_protobuf(tf, client.received(tf)[0][1]).transforms[0]
        out, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert time.monotonic() - began >= 10.0  # 10 s of swimming took 10 s
    # real time: the stamps are the wall clock's, not a sim time from 0
    assert abs(first.timestamp.seconds - time.time()) < 120
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['provenance']['graph'] == 'realtime'
    assert summary['servo_energy_j'] > 0.0  # the simulated servo's, unlike HIL's real one
    assert summary['provenance']['node_exit_codes']['foxglove_bridge'] == 0
    rows = (tmp_path / 'run' / 'trajectory.csv').read_text().splitlines()
    assert len(rows) > 50  # the recorded run, at the output rate
