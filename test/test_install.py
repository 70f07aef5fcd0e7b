"""Install/layout checks: executables, robosalmon_msgs interfaces, action round trip, versions.

These run after ``make setup`` (``make test`` does it first).
"""

import ast
import os
import re
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import Executor

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)  # pytest runs from the project's venv (make test)
INSTALL_EXE = REPO / 'install' / 'robosalmon_ros' / 'lib' / 'robosalmon_ros' / 'robosalmon'


def _clean_env() -> dict[str, str]:
    """An environment with nothing ROS-related sourced (no AMENT_PREFIX_PATH, PYTHONPATH, ...)."""
    return {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', str(REPO))}


def _run(cmd: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=120, check=False
    )


def _assert_ran(proc: subprocess.CompletedProcess[str]) -> None:
    output = proc.stdout + proc.stderr
    assert output.strip(), f'no output (exit {proc.returncode})'
    assert 'Traceback' not in output, output
    assert 'No module named' not in output, output


# (a) the console script in the venv runs with nothing sourced
def test_venv_console_script_runs_with_clean_env() -> None:
    exe = VENV / 'bin' / 'robosalmon'
    assert exe.is_file(), f'{exe} missing: run make setup'
    assert os.access(exe, os.X_OK)
    _assert_ran(_run([str(exe), '--help'], _clean_env()))


# (b) colcon's install layout: install/robosalmon_ros/lib/robosalmon_ros/<exe> (ros2 run layout)
def test_colcon_install_layout() -> None:
    assert INSTALL_EXE.is_file(), f'{INSTALL_EXE} missing: run make setup'
    assert os.access(INSTALL_EXE, os.X_OK)
    share = REPO / 'install' / 'robosalmon_ros' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'robosalmon_ros').is_file()
    assert (share / 'robosalmon_ros' / 'package.xml').is_file()


def test_colcon_executable_runs_by_path_and_sourced() -> None:
    _assert_ran(_run([str(INSTALL_EXE), '--help'], _clean_env()))
    script = f'source "{REPO}/install/setup.bash" && "{INSTALL_EXE}" --help'
    _assert_ran(_run(['bash', '-c', script], _clean_env()))


# (c) custom interfaces: import and CDR round trip
def test_messages_round_trip() -> None:
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.serialization import deserialize_message, serialize_message

    from robosalmon_msgs.action import FollowWaypoints
    from robosalmon_msgs.msg import (
        ControllerState,
        GuidanceStatus,
        HeadingReference,
        TailCommand,
        TailState,
    )

    tail = TailState(
        servo_angle_rad=0.1,
        servo_rate_rad_s=-0.2,
        servo_current_a=0.3,
        servo_voltage_v=6.0,
        servo_setpoint_rad=0.15,
        fin_tip_x_m=-0.4,
        fin_tip_y_m=0.05,
        fin_angle_rad=0.2,
        thrust_n=1.25,
        lateral_force_n=-0.5,
        yaw_moment_n_m=0.01,
    )
    tail.header.frame_id = 'base_link'
    tail.header.stamp.sec = 12
    tail.joint_angles_rad = [0.01 * i for i in range(10)]
    status = GuidanceStatus(
        state=GuidanceStatus.STATE_HOLDING,
        law='ilos',
        active_index=2,
        waypoint_count=4,
        distance_m=3.5,
        cross_track_m=-0.7,
        message='hi',
    )
    path = PathMsg()
    path.header.frame_id = 'map'
    for x in (1.0, 2.0):
        pose = PoseStamped()
        pose.pose.position.x = x
        path.poses.append(pose)
    samples = [
        tail,
        TailCommand(frequency_hz=1.2, amplitude_rad=0.3, offset_rad=-0.05),
        HeadingReference(yaw_rad=1.0, yaw_rate_rad_s=0.1),
        status,
        ControllerState(
            controller='smc',
            heading_error_rad=0.2,
            integrator=0.0,
            sliding_surface=0.4,
            offset_rad=0.1,
            saturated=True,
        ),
        FollowWaypoints.Goal(path=path),
        FollowWaypoints.Result(
            completed=True, waypoints_reached=2, mission_time_s=9.5, message='done'
        ),
        FollowWaypoints.Feedback(active_index=1, distance_remaining_m=4.0, cross_track_m=0.3),
    ]
    for msg in samples:
        back = deserialize_message(serialize_message(msg), type(msg))
        assert back == msg, type(msg).__name__

    assert len(TailState().joint_angles_rad) == 10
    assert [
        GuidanceStatus.STATE_IDLE,
        GuidanceStatus.STATE_ACTIVE,
        GuidanceStatus.STATE_COMPLETED,
        GuidanceStatus.STATE_REJECTED,
        GuidanceStatus.STATE_HOLDING,
    ] == [0, 1, 2, 3, 4]
    for msg_type in (TailState, TailCommand, HeadingReference, GuidanceStatus, ControllerState):
        fields = msg_type.get_fields_and_field_types()
        assert next(iter(fields.items())) == ('header', 'std_msgs/Header'), msg_type.__name__


# (d) FollowWaypoints action: server + client in one process, one feedback, one result
@pytest.fixture
def ros_context() -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def _spin_until(executor: Executor, pred: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


def test_follow_waypoints_action_round_trip(ros_context: Context) -> None:
    from action_msgs.msg import GoalStatus
    from geometry_msgs.msg import PoseStamped
    from rclpy.action.client import ActionClient
    from rclpy.action.server import ActionServer
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from robosalmon_msgs.action import FollowWaypoints

    node = Node('test_follow_waypoints', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)

    def execute(goal_handle: Any) -> Any:
        poses = goal_handle.request.path.poses
        goal_handle.publish_feedback(
            FollowWaypoints.Feedback(active_index=1, distance_remaining_m=2.5, cross_track_m=-0.25)
        )
        goal_handle.succeed()
        return FollowWaypoints.Result(
            completed=True, waypoints_reached=len(poses), mission_time_s=1.5, message='ok'
        )

    server: ActionServer[Any, Any, Any] = ActionServer(
        node, FollowWaypoints, 'follow_waypoints', execute
    )
    client: ActionClient[Any, Any, Any] = ActionClient(node, FollowWaypoints, 'follow_waypoints')
    try:
        assert _spin_until(executor, client.server_is_ready, 10.0), 'action server not discovered'
        feedback_topic = '/follow_waypoints/_action/feedback'
        assert _spin_until(executor, lambda: node.count_subscribers(feedback_topic) > 0, 10.0)

        goal = FollowWaypoints.Goal()
        goal.path.header.frame_id = 'map'
        for x, y in ((5.0, 0.0), (5.0, 5.0), (0.0, 5.0)):
            pose = PoseStamped()
            pose.pose.position.x, pose.pose.position.y = x, y
            goal.path.poses.append(pose)
        feedback: list[Any] = []
        send_future = client.send_goal_async(
            goal, feedback_callback=lambda msg: feedback.append(msg.feedback)
        )
        assert _spin_until(executor, send_future.done, 10.0), 'no goal response'
        goal_handle = send_future.result()
        assert goal_handle is not None and goal_handle.accepted
        result_future = goal_handle.get_result_async()
        assert _spin_until(executor, lambda: result_future.done() and bool(feedback), 10.0)
        response = result_future.result()
        assert response is not None
        assert response.status == GoalStatus.STATUS_SUCCEEDED
        assert response.result.completed
        assert response.result.waypoints_reached == 3
        assert response.result.message == 'ok'
        assert len(feedback) == 1
        assert feedback[0] == FollowWaypoints.Feedback(
            active_index=1, distance_remaining_m=2.5, cross_track_m=-0.25
        )
    finally:
        client.destroy()
        server.destroy()
        executor.shutdown()
        node.destroy_node()


# (e) one version everywhere
def test_versions_agree() -> None:
    root = ET.parse(REPO / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == 'robosalmon_ros'
    xml_version = root.findtext('version')

    setup_src = (REPO / 'setup.py').read_text(encoding='utf-8')
    match = re.search(r"^VERSION\s*=\s*('[^']*'|\"[^\"]*\")", setup_src, re.MULTILINE)
    assert match, 'setup.py: no VERSION = ... line'
    assert ast.literal_eval(match.group(1)) == xml_version

    msgs_root = ET.parse(REPO / 'msg_defs' / 'package.xml').getroot()
    assert msgs_root.findtext('name') == 'robosalmon_msgs'

    import robosalmon_ros

    version = getattr(robosalmon_ros, '__version__', None)
    if version is not None:
        assert version == xml_version
