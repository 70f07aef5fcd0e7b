"""The lock-step monitor's stall judgement (missions/lockstep.py), in process: what ends a
vehicle's run and what does not."""

import time
from collections.abc import Iterator

import pytest
import rclpy

from robosalmon_ros.interface.config import scenario_from_mapping
from robosalmon_ros.missions.lockstep import MissionMonitor


@pytest.fixture()
def monitor() -> Iterator[MissionMonitor]:
    context = rclpy.Context()
    rclpy.init(context=context)
    scenario = scenario_from_mapping({'waypoints': [{'north_m': 4.0, 'east_m': 0.0}]})
    node = MissionMonitor(scenario, None, 20.0, context, startup_timeout_s=60.0)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_a_vehicle_whose_run_has_ended_is_not_stalled(monitor: MissionMonitor) -> None:
    """A fish that completed its mission in a world while another swims on: its next tick
    never comes, and 20 s later it failed the world ('no complete tick 3888 for 20 s')."""
    monitor.started = True
    monitor.next_tick = 3888
    monitor.out.completed_tick = 3837
    monitor.out.done = True
    monitor.last_row_wall = time.monotonic() - 100.0
    monitor.check_silence()
    assert monitor.out.failure is None


def test_a_running_vehicle_silent_past_the_limit_is_stalled(monitor: MissionMonitor) -> None:
    monitor.started = True
    monitor.next_tick = 12
    monitor.last_row_wall = time.monotonic() - 21.0
    monitor.check_silence()
    assert monitor.out.failure is not None and 'no complete tick 12 for 20 s' in (
        monitor.out.failure), monitor.out.failure
    assert monitor.out.done


def test_a_dead_tick_source_ends_the_run_at_once(monitor: MissionMonitor) -> None:
    """A world clock (or plant) that exited grants no more ticks and has nothing to report: the
    run ends naming it, not 20 s later as a missing tick."""
    monitor.started = True
    monitor.next_tick = 40
    monitor.child_check = lambda: 'world_clock exited with code -9 (see run/world_clock.log)'
    monitor.check_silence()
    assert monitor.out.failure == 'world_clock exited with code -9 (see run/world_clock.log)'


def test_a_dead_node_of_the_loop_waits_for_the_plant_to_name_the_silent_input(
        monitor: MissionMonitor) -> None:
    monitor.started = True
    monitor.next_tick = 40
    monitor.child_check = lambda: 'fish1/heading_controller exited with code -9 (see its log)'
    monitor.check_silence()
    assert monitor.out.failure is None and monitor.dead_node is not None
    monitor.last_row_wall = time.monotonic() - 21.0  # the silence comes first: both named
    monitor.check_silence()
    assert monitor.out.failure is not None
    assert monitor.out.failure.startswith('fish1/heading_controller exited with code -9')
    assert 'no complete tick 40' in monitor.out.failure


def test_two_writers_of_a_vehicle_stream_are_named_with_where_they_run() -> None:
    """What the shore checks before tick 0 (two `robosalmon vehicle` in one namespace failed
    13 s into the run naming '/robosalmon/hardware_bridge' twice): each writer with its host
    and pid, from its status."""
    import os
    import socket

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from robosalmon_ros.interface import topics
    from robosalmon_ros.missions.realtime import second_writers
    from robosalmon_ros.runtime.diagnostics import Diagnostics, Whereabouts
    from robosalmon_ros.runtime.endpoints import advertise

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        shore = Node('shore', namespace='/writers_probe', context=context)
        whereabouts = Whereabouts(shore)
        bridges = [Node('hardware_bridge', namespace='/writers_probe', context=context)
                   for _ in range(2)]
        Diagnostics(bridges[0])
        for node in (shore, *bridges):
            executor.add_node(node)
        assert second_writers(shore, whereabouts) is None
        for bridge in bridges:
            advertise(bridge, topics.IMU)
        deadline = time.monotonic() + 20.0
        text = None
        where = f'(host {socket.gethostname()}, pid {os.getpid()})'
        while time.monotonic() < deadline and (text is None or where not in text):
            executor.spin_once(timeout_sec=0.1)
            text = second_writers(shore, whereabouts)
        assert text is not None and text.startswith('/writers_probe/imu/data has 2 publishers')
        assert f'/writers_probe/hardware_bridge {where}' in text, text
        assert 'two vehicles in one namespace' in text
    finally:
        nodes = executor.get_nodes()
        executor.shutdown()
        for node in nodes:  # (their endpoints leave the graph now, not at the lease's end)
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_two_nodes_of_one_name_are_two_places() -> None:
    """Two `robosalmon vehicle` in one namespace: both bridges report as
    /robosalmon/hardware_bridge; the writers were both named with the first one's pid."""
    from types import SimpleNamespace

    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from robosalmon_ros.runtime.diagnostics import Whereabouts

    places = Whereabouts()
    statuses = [DiagnosticStatus(name='/robosalmon/hardware_bridge', values=[
        KeyValue(key='host', value='vm'), KeyValue(key='pid', value=str(pid))])
        for pid in (7160, 7263)]
    places.take(DiagnosticArray(status=statuses))
    info = SimpleNamespace(node_namespace='/robosalmon', node_name='hardware_bridge')
    assert places.names([info, info]) == ('/robosalmon/hardware_bridge (host vm, pid 7160), '
                                          '/robosalmon/hardware_bridge (host vm, pid 7263)')
    other = SimpleNamespace(node_namespace='/', node_name='probe')
    assert places.names([other]) == '/probe'


def test_a_second_writer_before_tick_0_fails_the_start_only_once_it_lasts() -> None:
    """A vehicle killed and started again leaves its endpoints on the graph until their lease
    ends: a second writer then is no second vehicle yet. The shore refuses the start once one
    has lasted the nodes' own bound for a second publisher, and starts when it goes."""
    from robosalmon_ros.missions.realtime import HilWatch, lasting
    from robosalmon_ros.runtime.diagnostics import SECOND_PUBLISHER_ERROR_S

    watch = HilWatch()
    text = '/robosalmon/imu/data has 2 publishers (...)'
    assert lasting(watch, None, 100.0) is None and watch.second_writers_since is None
    assert lasting(watch, text, 100.0) is None and watch.second_writers_since == 100.0
    assert lasting(watch, text, 100.0 + SECOND_PUBLISHER_ERROR_S - 0.1) is None
    assert lasting(watch, text, 100.0 + SECOND_PUBLISHER_ERROR_S + 0.1) == text
    assert lasting(watch, None, 130.0) is None and watch.second_writers_since is None
