"""Bad bytes on the tick's topics: each node logs a WARN naming the input, keeps its last safe
state and never raises (the callbacks are called as the executor would call them)."""

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter

from robosalmon_ros.core.guidance import Waypoint
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import wire
from robosalmon_ros.interface.messages import path_from_waypoints
from robosalmon_ros.nodes.current_disturbance import CurrentDisturbance
from robosalmon_ros.nodes.heading_controller import HeadingController
from robosalmon_ros.nodes.los_guidance import LosGuidance
from robosalmon_ros.nodes.plant_simulator import PlantSimulator
from robosalmon_ros.nodes.tail_servo_driver import TailServoDriver
from robosalmon_ros.runtime.ticks import ns_stamp

ODOM_0 = m.odometry_bytes(np.zeros(16), 0)
WRONG_FRAME_ODOM = wire.encode_odometry(0, 'odom', 'base_link', (0, 0, 0, 0, 0, 0, 1), (0,) * 6)
GARBAGE = (b'', b'\x00\x01\x00\x00', b'\xff' * 40, ODOM_0[:50], b'\x00\x00\x00\x00' + ODOM_0[4:])


@contextmanager
def node_of(cls: type[Node]) -> Iterator[Any]:
    context = rclpy.Context()
    rclpy.init(context=context)
    node = cls(context=context)
    published: list[bytes] = []
    for pub in node.publishers:
        if pub.topic_name.endswith(('/odom', 'tail/command', 'tail/servo_setpoint',
                                    'guidance/heading_reference', 'env/current')):
            pub.publish = published.append  # type: ignore[method-assign]
    node.published = published
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def assert_warned(node: Any, what: str) -> None:
    assert node.diag.level == DiagnosticStatus.WARN
    assert what in node.diag.message, node.diag.message


@pytest.mark.parametrize('bad', GARBAGE)
def test_guidance_ignores_bad_odom(bad: bytes) -> None:
    with node_of(LosGuidance) as node:
        node.on_odom(bad)
        assert_warned(node, 'ignored odom')
        assert node.published == []
        node.on_odom(ODOM_0)  # a good tick afterwards is answered
        assert len(node.published) == 1
        assert wire.decode_heading_reference(node.published[0]).stamp_ns == 0


def test_guidance_and_controller_ignore_odom_in_the_wrong_frame() -> None:
    with node_of(LosGuidance) as guidance:
        guidance.on_odom(WRONG_FRAME_ODOM)
        assert_warned(guidance, "'odom'")
        assert guidance.published == []
    with node_of(HeadingController) as controller:
        controller.on_odom(WRONG_FRAME_ODOM)
        assert_warned(controller, 'frames')
        assert controller.odoms == {}


@pytest.mark.parametrize('bad', GARBAGE)
def test_controller_ignores_bad_odom_and_reference(bad: bytes) -> None:
    with node_of(HeadingController) as node:
        node.on_odom(bad)
        assert_warned(node, 'ignored odom')
        node.on_reference(bad[:20])  # 50 bytes of an Odometry would pass for a reference
        assert_warned(node, 'ignored the heading reference')
        assert node.published == []
        node.on_odom(ODOM_0)
        node.on_reference(wire.encode_heading_reference(0, math.pi / 2, 0.0, 'map'))
        assert len(node.published) == 1
        assert math.isfinite(wire.decode_tail_command(node.published[0]).values[2])


def test_controller_holds_the_offset_on_a_nan_reference() -> None:
    with node_of(HeadingController) as node:
        node.on_odom(ODOM_0)
        node.on_reference(wire.encode_heading_reference(0, 1.0, 0.0, 'map'))
        first = wire.decode_tail_command(node.published[-1]).values[2]
        node.on_odom(m.odometry_bytes(np.zeros(16), 20_000_000))
        node.on_reference(wire.encode_heading_reference(20_000_000, math.nan, 0.0, 'map'))
        assert_warned(node, 'holding the last offset')
        assert wire.decode_tail_command(node.published[-1]).values[2] == first


@pytest.mark.parametrize('bad', GARBAGE)
def test_driver_ignores_bad_commands(bad: bytes) -> None:
    with node_of(TailServoDriver) as node:
        node.on_command(bad[:20])  # (50 bytes of an Odometry pass for a command)
        assert_warned(node, 'ignored tail/command')
        assert node.published == []
        node.on_command(wire.encode_tail_command(0, 1.0, 10.0, -7.0))  # far out of range
        (angle, _) = m.servo_from_joint_state(wire.decode_joint_state(node.published[-1]))
        assert abs(angle) <= math.radians(45.0)


@pytest.mark.parametrize('bad', GARBAGE)
def test_plant_ignores_bad_setpoints_and_currents(bad: bytes) -> None:
    with node_of(PlantSimulator) as node:
        node.started = True  # as after the start barrier, at tick 0
        node.on_setpoint(bad)
        assert_warned(node, 'ignored tail/servo_setpoint')
        node.on_current(bad)
        assert_warned(node, 'ignored env/current')
        wrong_joint = wire.encode_joint_state(0, ('elbow',), (0.1,))
        node.on_setpoint(wrong_joint)
        assert_warned(node, "'tail_servo'")
        wrong_frame = wire.encode_twist_stamped(0, 'base_link', (0.1, 0.0, 0.0))
        node.on_current(wrong_frame)
        assert_warned(node, 'frame')
        assert node.k == 0 and node.published == []  # tick 0 still waits for good inputs
        node.on_setpoint(m.joint_state_bytes(0.1, 0.0, 0))
        node.on_current(m.current_bytes(np.zeros(3), 0))
        assert node.k == 1
        assert wire.decode_odometry(node.published[-1]).stamp_ns == 20_000_000


def test_current_node_ignores_bad_odom() -> None:
    with node_of(CurrentDisturbance) as node:
        node.on_odom(b'\x00\x01')
        assert_warned(node, 'ignored odom')
        assert node.published == []
        node.on_odom(ODOM_0)
        assert wire.decode_twist_stamped(node.published[-1]).frame_id == 'map'


def ticks_of(cls: type[Node], feed: list[tuple[str, Any]]) -> list[bytes]:
    """What a lock-step node publishes on its tick outputs, fed (callback name, argument) in
    turn; ``set_parameters`` takes a list of Parameter."""
    with node_of(cls) as node:
        for callback, data in feed:
            getattr(node, callback)(data)
        return list(node.published)


# integral LOS on a mission, so that a second step of a tick would show in the next one
ILOS_MISSION = [
    ('set_parameters', [Parameter('law', value='ilos')]),
    ('on_path', path_from_waypoints((Waypoint(20.0, 5.0), Waypoint(40.0, 5.0)), ns_stamp(0))),
]


def odom_at(k: int, yaw_rad: float = 0.0) -> bytes:
    x = np.zeros(16)
    # 1 m north and east a tick: off the mission's first leg from tick 1 on, where ILOS
    # integrates the cross-track error
    x[0] = x[1] = float(k)
    x[5] = yaw_rad  # NED yaw (model.md state: position, Euler angles, velocities, servo)
    return m.odometry_bytes(x, k * 20_000_000)


def ref_at(k: int) -> bytes:
    return wire.encode_heading_reference(k * 20_000_000, 0.3, 0.0, m.WORLD_FRAME)


def command_at(k: int) -> bytes:
    return wire.encode_tail_command(k * 20_000_000, 1.0, math.radians(20.0), 0.1)


@pytest.mark.parametrize(('cls', 'setup', 'tick'), [
    (LosGuidance, ILOS_MISSION, lambda k: [('on_odom', odom_at(k, 0.2))]),
    (HeadingController, [], lambda k: [('on_odom', odom_at(k, 0.2)), ('on_reference', ref_at(k))]),
    (TailServoDriver, [], lambda k: [('on_command', command_at(k))]),
])
def test_a_repeated_tick_gets_the_held_answer_not_a_second_step(
        cls: type[Node], setup: list[tuple[str, Any]], tick: Any) -> None:
    """The plant sends odom(0) again when a peer lost it: the node re-sends its answer to the
    tick, byte for byte, without stepping its state again (the next tick is answered as if the
    repeat never came)."""
    once = ticks_of(cls, setup + tick(0) + tick(1) + tick(2))
    twice = ticks_of(cls, setup + tick(0) + tick(1) + tick(1) + tick(2))
    n = len(once) // 3  # messages per tick
    assert n >= 1 and len(once) == 3 * n
    assert twice[:2 * n] == once[:2 * n]
    assert twice[2 * n:3 * n] == once[n:2 * n]  # the held answer to tick 1, again
    assert twice[3 * n:] == once[2 * n:]  # tick 2 as without the repeat


def test_the_plant_sends_odom_of_tick_0_again_while_its_inputs_are_missing() -> None:
    from robosalmon_ros.nodes.plant_simulator import TICK0_RESEND_S

    with node_of(PlantSimulator) as node:
        node.started = True
        node.publish_tick()
        assert len(node.published) == 1
        node.check_stall()
        assert len(node.published) == 1  # not at once
        node.waiting_since -= TICK0_RESEND_S + 0.1
        node.check_stall()
        assert node.published == [node.published[0]] * 2  # odom(0) again, the same bytes
        node.check_stall()
        assert len(node.published) == 2  # once a period
        node.on_setpoint(m.joint_state_bytes(0.1, 0.0, 0))
        node.on_current(m.current_bytes(np.zeros(3), 0))
        assert node.k == 1 and len(node.published) == 3
        node.waiting_since -= 10 * TICK0_RESEND_S
        node.resent_at -= 10 * TICK0_RESEND_S
        node.check_stall()
        assert len(node.published) == 3  # after tick 0 every link has delivered: no resend


def test_real_time_schedules_count_from_the_first_odom_not_the_epoch() -> None:
    """On the wall clock (lockstep false) odom is stamped with the epoch: a heading step at
    t = 100 s is 100 s after the first odom, not long past (it was applied at once)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = LosGuidance(context=context, parameter_overrides=[
        Parameter('lockstep', value=False), Parameter('heading_steps.t_s', value=[100.0]),
        Parameter('heading_steps.yaw_deg', value=[90.0])])
    sent: list[bytes] = []
    node.ref_pub.publish = sent.append  # type: ignore[method-assign]
    try:
        epoch_ns = 1_765_990_000 * 1_000_000_000
        for k in range(3):
            node.on_odom(m.odometry_bytes(np.zeros(16), epoch_ns + k * 20_000_000))
        yaws = [wire.decode_heading_reference(d).values[0] for d in sent]
        # ENU yaw of NED 0 (north) is pi/2; the 90 deg step (NED east, ENU 0) is not yet due
        assert yaws == [pytest.approx(math.pi / 2)] * 3
        assert node.run_time.seconds(epoch_ns + 101 * 1_000_000_000) == pytest.approx(101.0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_the_plant_clamps_a_setpoint_beyond_the_servos_travel_and_says_so() -> None:
    """A second publisher on tail/servo_setpoint with 1e9 rad drove the simulated servo to
    1616 deg; the plant keeps every setpoint inside the servo's travel, with a WARN that clears
    when the setpoints are good again."""
    with node_of(PlantSimulator) as node:
        limit = node.max_setpoint_rad
        assert limit == pytest.approx(math.radians(45.0))
        node.on_setpoint(m.joint_state_bytes(1e9, 0.0, 0))
        assert node.latest_setpoint == limit and node.setpoints[0] == limit
        assert_warned(node, 'clamped a tail/servo_setpoint of 1e+09 rad')
        node.on_setpoint(m.joint_state_bytes(-7.0, 0.0, 20_000_000))
        assert node.setpoints[1] == -limit
        node.on_setpoint(m.joint_state_bytes(0.1, 0.0, 40_000_000))
        assert node.setpoints[2] == 0.1
        assert node.diag.level == DiagnosticStatus.OK
        assert node.diag.values['clamped_setpoints'] == 2


def test_the_plant_holds_the_last_current_for_an_absurd_one() -> None:
    """env/current at 1e6 m/s made the state diverge and the plant raise out of its callback:
    the plant holds the last current for that tick (the lock-step goes on), with a WARN that
    clears when the currents are good again."""
    with node_of(PlantSimulator) as node:
        node.started = True
        node.on_current(m.current_bytes(np.array([0.1, 0.0, 0.0]), 0))
        node.on_setpoint(m.joint_state_bytes(0.1, 0.0, 0))
        assert node.k == 1
        node.on_current(m.current_bytes(np.array([1e6, 0.0, 0.0]), 20_000_000))
        assert_warned(node, 'ignored an env/current of 1e+06 m/s')
        node.on_setpoint(m.joint_state_bytes(0.1, 0.0, 20_000_000))
        assert node.k == 2 and np.isfinite(node.state.x).all()
        assert node.latest_current.tolist() == [0.1, 0.0, 0.0]
        node.on_current(m.current_bytes(np.array([0.2, 0.0, 0.0]), 40_000_000))
        assert node.diag.level == DiagnosticStatus.OK


def test_a_step_that_diverges_holds_the_last_state_with_an_error() -> None:
    """The node never exits on its input: a step that leaves the finite numbers keeps the last
    state and tick, and says so (an ERROR: the run cannot go on)."""
    with node_of(PlantSimulator) as node:
        before = node.state
        # what the inputs' checks keep out (1e6 m/s diverged before they existed)
        assert node.integrate(0.0, np.array([1e6, 0.0, 0.0])) is False
        assert node.state is before and node.k == 0
        assert node.diag.level == DiagnosticStatus.ERROR
        assert 'the state diverged at tick 1' in node.diag.message


def test_hil_ignores_a_measured_rate_no_servo_reaches() -> None:
    """A pot glitch (ADC 0 then 1023, 1 us apart) came through as 4.7e6 rad/s and the plant
    died at tick 133: it keeps the last measurement, with a WARN."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = PlantSimulator(context=context, parameter_overrides=[
        Parameter('servo_source', value='measured'), Parameter('lockstep', value=False)])
    try:
        node.on_measured(m.joint_state_bytes(0.2, 1.0, 0))
        good = node.measured
        assert good is not None
        node.on_measured(m.joint_state_bytes(-2.3, 4.7e6, 1000))
        assert node.measured is good
        assert_warned(node, 'ignored a servo measurement at 4.7e+06 rad/s')
        node.on_measured(m.joint_state_bytes(0.21, 1.0, 2000))
        assert node.diag.level == DiagnosticStatus.OK
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


class FullWriter:
    """A publisher's publish whose writer history is full (a reader that does not take its
    messages): it raises as rclpy does until ``full`` is cleared, then keeps what it sends."""

    def __init__(self) -> None:
        self.full = True
        self.sent: list[bytes] = []

    def __call__(self, data: bytes) -> None:
        from rclpy._rclpy_pybind11 import RCLError

        if self.full:
            raise RCLError('Failed to publish: cannot publish data')
        self.sent.append(data)


def test_a_publish_that_fails_is_tried_again_and_named_after_the_stall_time() -> None:
    """A reader that does not take its messages made publish raise (RCLError) and the plant
    exit 1: the outbox keeps the message and those after it, tries again, reports an ERROR
    naming the topic after stall_timeout_s (not a stall of the plant's inputs), and clears
    when the messages go out."""
    with node_of(PlantSimulator) as node:
        writer = FullWriter()
        node.odom_pub.publish = writer
        node.started = True
        node.publish_tick()
        assert writer.sent == [] and node.outbox.blocked
        node.outbox.failing_since -= node.table.value('stall_timeout_s') + 1.0
        node.waiting_since -= 100.0  # the plant's own stall check must not blame its inputs
        node.check_stall()
        node.outbox.flush()
        level, message = node.diag.effective()  # the outbox's, over the plant's own status
        assert level == DiagnosticStatus.ERROR
        assert message.startswith('cannot publish /odom for ')
        assert node.diag.level == DiagnosticStatus.OK  # the plant itself did not stall
        writer.full = False
        node.outbox.flush()
        assert [wire.decode_odometry(d).stamp_ns for d in writer.sent] == [0]
        assert not node.outbox.blocked and node.diag.effective()[0] == DiagnosticStatus.OK


def test_an_odom_stamped_far_ahead_is_ignored_not_stepped_to() -> None:
    """A garbage stamp of tick 1e10 kept current_disturbance stepping its process for hours
    (found by the graph fuzz): it is ignored with a WARN, and the next tick is answered."""
    from robosalmon_ros.runtime.ticks import MAX_TICKS_AHEAD

    with node_of(CurrentDisturbance) as node:
        node.on_odom(m.odometry_bytes(np.zeros(16), 10**10 * 20_000_000))
        assert_warned(node, 'ignored odom of tick 10000000000')
        assert node.state.index == 0 and node.published == []
        # a node that joins a running graph catches up once
        node.on_odom(m.odometry_bytes(np.zeros(16), 50_000 * 20_000_000))
        assert node.state.index == 50_000 and len(node.published) == 1
        node.on_odom(m.odometry_bytes(np.zeros(16), (50_001 + MAX_TICKS_AHEAD) * 20_000_000))
        assert_warned(node, 'ticks ahead of tick 50000')
        assert node.state.index == 50_000 and len(node.published) == 1


def test_odom_that_is_no_vehicles_state_is_refused_by_its_readers() -> None:
    """Finite but absurd odom (a position of 1e9 m, 2**31 m/s) was steered by; guidance and the
    controller refuse it with a WARN; the columns of a recorded run take it as it was."""
    x = np.zeros(16)
    x[6] = 2.0 ** 31  # surge, m/s
    absurd = m.odometry_bytes(x, 0)
    problem = m.odom_from_bytes(absurd)[2]
    assert problem is not None and 'beyond 100 m/s' in problem
    assert m.measurement_from_bytes(absurd)[1].u_m_s == 2.0 ** 31
    with node_of(LosGuidance) as node:
        node.on_odom(absurd)
        assert_warned(node, 'ignored odom: odom velocity')
        # the tick is answered all the same, with the last reference (the lock-step goes on)
        assert len(node.published) == 1
    with node_of(HeadingController) as node:
        node.on_reference(ref_at(0))
        node.on_odom(absurd)
        assert_warned(node, 'holding the last offset')
        assert wire.decode_tail_command(node.published[-1]).values[2] == 0.0


def test_a_diverged_plant_is_not_reported_as_stalled() -> None:
    """After a step that diverged the tick waits for ever; the status keeps the cause."""
    with node_of(PlantSimulator) as node:
        node.started = True
        node.integrate(0.0, np.array([1e6, 0.0, 0.0]))
        node.waiting_since -= 100.0
        node.check_stall()
        assert node.diag.message.startswith('the state diverged')


def test_the_controller_ignores_a_stamp_beyond_any_run_and_answers_its_ticks() -> None:
    """A reference stamped at tick 1e10 would wait for its odom for ever; a replay's odom may
    lead its references by thousands of ticks, which is no reason to drop them."""
    with node_of(HeadingController) as node:
        node.on_reference(wire.encode_heading_reference(10**10 * 20_000_000, 0.3, 0.0,
                                                        m.WORLD_FRAME))
        assert_warned(node, 'ignored an input of tick 10000000000')
        assert node.refs == {}
        node.on_odom(odom_at(0))
        node.on_reference(ref_at(0))
        assert len(node.published) == 1  # tick 0 answered
        for k in range(1, 3001):  # odom far ahead of its references: all kept
            node.on_odom(odom_at(k))
        assert len(node.odoms) == 3000
        node.on_reference(ref_at(1))
        assert len(node.published) == 2 and 1 not in node.odoms


def test_a_lock_step_outbox_drops_nothing_however_long_its_reader_lags() -> None:
    """A replay's open-loop stream queued more than 1000 answers behind a slow reader and the
    oldest were dropped (ticks skipped, replay-check failed): lock-step messages all wait."""
    from robosalmon_ros.runtime.outbox import PUBLISH_QUEUE_MAX

    with node_of(TailServoDriver) as node:
        writer = FullWriter()
        node.pub.publish = writer
        for k in range(PUBLISH_QUEUE_MAX + 500):
            node.on_command(wire.encode_tail_command(k * 20_000_000, 1.0, 0.2, 0.0))
        writer.full = False
        node.answers.outbox.flush()
        stamps = [wire.decode_joint_state(d).stamp_ns for d in writer.sent]
        assert stamps == [k * 20_000_000 for k in range(PUBLISH_QUEUE_MAX + 500)]


def test_guidance_answers_each_path_naming_it_and_says_a_waiting_one_again_to_new_readers(
        ) -> None:
    """Every answer to a path names it by its stamp (QUEUED, identical to the active mission,
    REJECTED); a new status reader while the path waits hears each sender's QUEUED again; once
    the mission runs, a new reader hears none."""
    from types import SimpleNamespace

    from robosalmon_msgs.msg import GuidanceStatus
    from robosalmon_ros.nodes.los_guidance import PATH_ANSWER_HOLD_S

    def answers(node: Any) -> list[tuple[int, str]]:
        statuses = [wire.decode_guidance_status(d) for d in node.status_out]
        node.status_out.clear()
        return [(s.state, s.message) for s in statuses]

    square = (Waypoint(10.0, 0.0), Waypoint(10.0, 10.0))
    with node_of(LosGuidance) as node:
        node.status_out = []
        node.status_pub.publish = node.status_out.append
        matched = SimpleNamespace(total_count=node.status_readers)
        node.on_path(path_from_waypoints(square, ns_stamp(5)))
        node.on_path(path_from_waypoints(square, ns_stamp(7)))  # a second sender, same path
        queued = int(GuidanceStatus.STATE_QUEUED)
        assert answers(node) == [(queued, 'queued 2 waypoints (path stamp 5 ns)'),
                                 (queued, 'queued 2 waypoints (path stamp 7 ns)')]
        assert m.answers_path('queued 2 waypoints (path stamp 5 ns)', 5)
        assert not m.answers_path('queued 2 waypoints (path stamp 15 ns)', 5)
        assert not m.answers_path('queued 2 waypoints (path stamp -5 ns)', 5)
        matched.total_count += 1
        node.on_status_matched(matched)  # a reader matched late: both senders' answers again
        assert [text for _, text in answers(node)] == [
            'queued 2 waypoints (path stamp 5 ns)', 'queued 2 waypoints (path stamp 7 ns)']
        node.on_status_matched(matched)  # (an unmatch, or the same count again): nothing
        assert answers(node) == []
        node.on_path(path_from_waypoints((Waypoint(10.0, 0.0), Waypoint(10.2, 0.0)),
                                         ns_stamp(9)))
        [(state, text)] = answers(node)  # two waypoints within the acceptance radius
        assert state == GuidanceStatus.STATE_REJECTED and m.answers_path(text, 9), text
        node.on_odom(ODOM_0)  # tick 0 starts the mission
        node.status_out.clear()
        matched.total_count += 1
        node.on_status_matched(matched)
        assert answers(node) == []  # the path no longer waits
        node.on_path(path_from_waypoints(square, ns_stamp(11)))  # identical to the active
        identical = [(queued, m.path_answer('identical to the active mission: ignored', 11))]
        assert answers(node) == identical
        matched.total_count += 1
        node.on_status_matched(matched)  # a reader matched late hears it too, for a while
        assert answers(node) == identical
        node.recent_answers = [(t - PATH_ANSWER_HOLD_S, a) for t, a in node.recent_answers]
        matched.total_count += 1
        node.on_status_matched(matched)
        assert answers(node) == []


def test_guidance_refuses_a_path_beyond_ten_kilometres_of_the_vehicle() -> None:
    """A path to (1e308, 1e308) was taken and swum at until the run's time-out. A waypoint more
    than MAX_WAYPOINT_RANGE_M from the vehicle is rejected, naming it; one that came before the
    first odom is judged from the first odom's position."""
    from robosalmon_msgs.msg import GuidanceStatus
    from robosalmon_ros.core.guidance import MAX_WAYPOINT_RANGE_M

    rejected = int(GuidanceStatus.STATE_REJECTED)
    far = (Waypoint(1e308, 1e308), Waypoint(1e308, 0.0))
    with node_of(LosGuidance) as node:
        node.status_out = []
        node.status_pub.publish = node.status_out.append
        node.on_path(path_from_waypoints((Waypoint(MAX_WAYPOINT_RANGE_M + 5.0, 0.0),
                                          Waypoint(0.0, 5.0)), ns_stamp(3)))
        assert node.pending_path is not None  # no position yet: judged at the first odom
        node.on_odom(ODOM_0)
        statuses = [wire.decode_guidance_status(d) for d in node.status_out]
        assert [s.state for s in statuses if s.state == rejected] == [rejected]
        text = next(s.message for s in statuses if s.state == rejected)
        assert 'from the vehicle' in text and m.answers_path(text, 3), text
        assert node.mission is None
        node.status_out.clear()
        node.on_path(path_from_waypoints(far, ns_stamp(4)))
        [status] = [wire.decode_guidance_status(d) for d in node.status_out]
        assert status.state == rejected and 'more than 10000 m' in status.message, status
        node.status_out.clear()
        node.on_path(path_from_waypoints((Waypoint(MAX_WAYPOINT_RANGE_M - 5.0, 0.0),
                                          Waypoint(0.0, 5.0)), ns_stamp(5)))
        [status] = [wire.decode_guidance_status(d) for d in node.status_out]
        assert status.state == GuidanceStatus.STATE_QUEUED, status
