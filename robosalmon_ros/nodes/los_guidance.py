"""los_guidance: waypoint manager and LOS guidance.

Inputs: ``odom``; ``waypoints`` (nav_msgs/Path, frame ``map``, reliable + transient-local); the
``follow_waypoints`` action. Outputs every tick: ``guidance/heading_reference`` (ENU yaw and yaw
rate) and ``guidance/status``. A new path replaces the active mission, an identical one is
ignored (a path still waiting gives way to it), an empty one ends it (the vehicle holds its
heading). A path with NaN/infinite values, a waypoint beyond MAX_WAYPOINT_RANGE_M of the vehicle
(judged at the first odom for a path that came before it), a wrong frame id or unusable legs is
rejected with a log line and a status; the active mission carries on. Each path is answered on
``guidance/status`` (QUEUED or REJECTED) naming it by its stamp; an answer is said again to a
status reader that matches while its path waits, or within PATH_ANSWER_HOLD_S. The law and its
parameters switch at run time, at the next tick.
"""

import math
from typing import Any

from nav_msgs.msg import Path
from rclpy._rclpy_pybind11 import RMWError
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future

from robosalmon_msgs.action import FollowWaypoints
from robosalmon_msgs.msg import GuidanceStatus
from robosalmon_ros.core import frames, warmup
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.guidance import (
    STATE_ACTIVE,
    STATE_COMPLETED,
    GuidanceParams,
    GuidanceState,
    Waypoint,
    guidance_step,
    start_mission,
    validate_waypoints,
)
from robosalmon_ros.core.schedule import schedule_value
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.runtime.diagnostics import Diagnostics
from robosalmon_ros.runtime.endpoints import advertise, subscribe
from robosalmon_ros.runtime.lifecycle import run_node
from robosalmon_ros.runtime.outbox import Outbox, TickAnswers
from robosalmon_ros.runtime.parameters import ParamTable, StartupError
from robosalmon_ros.runtime.ticks import RunTime, stamp_ns, wall_seconds

# an answer to a path identical to the active mission (no path waits for it) is said again to
# a status reader that matches this long after it (a sender's reader guidance matched late)
PATH_ANSWER_HOLD_S = 10.0
PATH_ANSWERS_KEPT = 10  # of each kind: the senders' answers said again, the latest


class LosGuidance(Node):
    """Waypoint missions with pursuit, lookahead, integral or adaptive LOS (model.md §6)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('los_guidance', **kwargs)
        self.table = ParamTable(self, 'los_guidance', on_change=self.on_params)
        try:
            self.params = self.make_params(self.table.values())
            self.steps = self.read_steps(self.table.values())
        except RoboSalmonError as exc:
            raise StartupError(str(exc)) from None
        self.pending_params: GuidanceParams | None = None
        self.dt = 1.0 / self.table.value('tick_hz')
        self.lockstep = bool(self.table.value('lockstep'))
        self.run_time = RunTime(self.lockstep)
        self.mission_start_s = 0.0
        self.mission: GuidanceState | None = None
        self.pending_path: tuple[Waypoint, ...] | None = None
        self.pending_stamp_ns = 0  # the waiting path's header stamp (its answers name it)
        # the vehicle's (north, east) at the last usable odom: a new path's range is from here
        self.position: tuple[float, float] | None = None
        self.pending_clear = False
        self.hold_yaw: float | None = None
        self.last_yaw = 0.0
        self.goal: ServerGoalHandle[Any, Any, Any] | None = None
        self.goal_done: Future[FollowWaypoints.Result] | None = None
        self.ref_pub = advertise(self, topics.HEADING_REFERENCE)
        # a path's answer goes out once, on a volatile stream: a reader this writer has not
        # matched yet (the mission's, discovery on a loaded machine) would never hear it, so a
        # reader that matches while the path waits (or soon after, see PATH_ANSWER_HOLD_S)
        # hears it again
        self.queued_answers: list[bytes] = []  # the QUEUED statuses of pending_path
        self.recent_answers: list[tuple[float, bytes]] = []  # (wall s, status) of other paths
        self.status_readers = 0  # readers ever matched (the event's total count)
        self.status_pub = advertise(self, topics.GUIDANCE_STATUS, PublisherEventCallbacks(
            matched=self.on_status_matched))
        self.answers = TickAnswers()  # its outbox comes with the diagnostics
        # the tick's messages travel serialized (see interface/wire.py)
        subscribe(self, topics.ODOM, self.on_odom, raw=True)
        # raw, so that bytes that are no Path are a WARN (rmw drops them without a word)
        subscribe(self, topics.WAYPOINTS, self.on_path_bytes, raw=True)
        self.goals_queued = 0  # accepted, execute not yet returned
        self.action = ActionServer(
            self, FollowWaypoints, topics.FOLLOW_WAYPOINTS.name, execute_callback=self.execute,
            goal_callback=self.on_goal, cancel_callback=lambda _g: CancelResponse.ACCEPT,
            goal_service_qos_profile=topics.REQUEST_QOS,
            result_service_qos_profile=topics.REQUEST_QOS,
            cancel_service_qos_profile=topics.REQUEST_QOS,
        )
        self.diag = Diagnostics(self)
        self.answers.outbox = Outbox(self, self.diag, self.lockstep)
        self.diag.set(0, 'idle: no mission')

    # ---- parameters -----------------------------------------------------------------------------
    @staticmethod
    def make_params(p: dict[str, Any]) -> GuidanceParams:
        return GuidanceParams(
            law=p['law'], acceptance_radius_m=p['acceptance_radius_m'],
            lookahead_m=p['lookahead_m'], ilos_kappa=p['ilos_kappa'],
            alos_gamma=p['alos_gamma'],
        )

    @staticmethod
    def read_steps(p: dict[str, Any]) -> tuple[tuple[float, float], ...]:
        times, yaws = list(p['heading_steps.t_s']), list(p['heading_steps.yaw_deg'])
        if len(times) != len(yaws) or times != sorted(times):
            raise RoboSalmonError('heading_steps.t_s must be increasing and as long as yaw_deg')
        return tuple((t, math.radians(y)) for t, y in zip(times, yaws, strict=True))

    def on_params(self, changed: dict[str, Any]) -> str | None:
        values = {**self.table.values(), **changed}
        try:
            self.pending_params = self.make_params(values)
            self.steps = self.read_steps(values)
        except RoboSalmonError as exc:
            return str(exc)
        return None

    # ---- missions -------------------------------------------------------------------------------
    def accept_path(self, waypoints: tuple[Waypoint, ...], source: str,
                    path_stamp_ns: int = 0) -> str | None:
        """Validate and queue a mission; returns the reason when it is rejected. The answer
        (a QUEUED status) names the path by ``path_stamp_ns``, its header stamp."""
        if not waypoints:
            self.pending_path = None
            self.pending_clear = True
            self.get_logger().info(f'empty {source}: mission ended, holding the heading')
            return None
        try:
            waypoints = validate_waypoints(waypoints, self.params.acceptance_radius_m,
                                           self.position)
        except RoboSalmonError as exc:
            return str(exc)
        active = self.mission.waypoints if self.mission is not None else None
        if waypoints == active:
            # the newest path wins: one that waited gives way to the active mission
            self.pending_path = None
            self.pending_clear = False
            self.get_logger().info(f'{source} identical to the active mission: ignored')
            answer = self.answer_path('identical to the active mission: ignored',
                                      len(waypoints), path_stamp_ns)
            self.recent_answers = [*self.recent_answers, (wall_seconds(), answer)][
                -PATH_ANSWERS_KEPT:]
            return None
        if waypoints != self.pending_path:
            self.pending_path = waypoints
            self.pending_stamp_ns = path_stamp_ns
            self.pending_clear = False
            self.queued_answers = []
            self.get_logger().info(f'{source}: new mission of {len(waypoints)} waypoints')
        # tells a waiting mission command (or robosalmon waypoints) that the path is here,
        # before tick 0 too
        answer = self.answer_path(f'queued {len(waypoints)} waypoints', len(waypoints),
                                  path_stamp_ns)
        # (each sender of the waiting path keeps its own answer: the last few are said again)
        self.queued_answers = [*self.queued_answers, answer][-PATH_ANSWERS_KEPT:]
        return None

    def answer_path(self, text: str, count: int, path_stamp_ns: int) -> bytes:
        """A QUEUED status answering the path stamped ``path_stamp_ns``: published, and
        returned."""
        queued = self.status(int(GuidanceStatus.STATE_QUEUED),
                             message=m.path_answer(text, path_stamp_ns),
                             stamp_ns=self.get_clock().now().nanoseconds)
        data = self.status_bytes(queued._replace(active_index=0, waypoint_count=count))
        self.answers.publish(self.status_pub, data)
        return data

    def on_status_matched(self, info: QoSPublisherMatchedInfo) -> None:
        """A new guidance/status reader: the QUEUED answers of the path waiting for its tick,
        and those of paths identical to the active mission in the last PATH_ANSWER_HOLD_S, again
        (the readers matched before hear them twice)."""
        new_reader = info.total_count > self.status_readers
        self.status_readers = info.total_count
        if not new_reader:
            return
        now = wall_seconds()
        self.recent_answers = [(t, a) for t, a in self.recent_answers
                               if now - t < PATH_ANSWER_HOLD_S]
        again = [a for _, a in self.recent_answers]
        if self.pending_path is not None:
            again += self.queued_answers
        for answer in again:
            self.answers.publish(self.status_pub, answer)

    def reject(self, reason: str, source: str, path_stamp_ns: int) -> None:
        self.get_logger().error(f'rejected {source}: {reason}; the active mission carries on')
        self.diag.ignored(f'rejected {source}: {reason}')
        self.publish_status(self.status(int(GuidanceStatus.STATE_REJECTED),
                                        message=m.path_answer(reason, path_stamp_ns)))

    def on_path_bytes(self, data: bytes) -> None:
        try:
            msg = deserialize_message(data, Path)
        except (RMWError, ValueError, MemoryError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.diag.ignored(f'ignored {topics.WAYPOINTS.name}: not a nav_msgs/Path ({reason})')
            return
        self.on_path(msg)

    def on_path(self, msg: Path) -> None:
        path_stamp_ns = stamp_ns(msg.header.stamp)
        try:
            waypoints = m.waypoints_from_path(msg)
        except RoboSalmonError as exc:
            self.reject(str(exc), topics.WAYPOINTS.name, path_stamp_ns)
            return
        reason = self.accept_path(waypoints, topics.WAYPOINTS.name, path_stamp_ns)
        if reason:
            self.reject(reason, topics.WAYPOINTS.name, path_stamp_ns)
        elif self.goal is not None and waypoints:
            self.finish_goal(aborted=True, message='preempted by a waypoints message')

    def on_goal(self, goal: FollowWaypoints.Goal) -> GoalResponse:
        try:
            waypoints = m.waypoints_from_path(goal.path)
            if not waypoints:
                raise RoboSalmonError('the goal has no poses')
            validate_waypoints(waypoints, self.params.acceptance_radius_m, self.position)
        except RoboSalmonError as exc:
            self.reject(str(exc), 'follow_waypoints goal', stamp_ns(goal.path.header.stamp))
            return GoalResponse.REJECT
        if self.goals_queued >= topics.GOALS_QUEUED_MAX:
            # each goal preempts the one before: a burst is answered, its excess rejected
            self.get_logger().warning(
                f'rejected a follow_waypoints goal: {self.goals_queued} are queued already '
                f'(at most {topics.GOALS_QUEUED_MAX})')
            return GoalResponse.REJECT
        self.goals_queued += 1
        return GoalResponse.ACCEPT

    async def execute(self, goal_handle: ServerGoalHandle[Any, Any, Any]
                      ) -> FollowWaypoints.Result:
        if self.goal is not None:
            self.finish_goal(aborted=True, message='preempted by a new goal')
        waypoints = m.waypoints_from_path(goal_handle.request.path)
        self.mission = None  # a new goal restarts even an identical mission
        self.accept_path(waypoints, 'follow_waypoints goal',
                         stamp_ns(goal_handle.request.path.header.stamp))
        self.goal = goal_handle
        done: Future[FollowWaypoints.Result] = Future()
        self.goal_done = done
        try:
            result: FollowWaypoints.Result = await done
        finally:
            self.goals_queued -= 1
        return result

    def finish_goal(self, aborted: bool = False, canceled: bool = False,
                    message: str = '') -> None:
        goal, done = self.goal, self.goal_done
        self.goal = None
        self.goal_done = None
        if goal is None or done is None:
            return
        mission = self.mission
        result = FollowWaypoints.Result()
        result.completed = bool(mission and mission.mission_state == STATE_COMPLETED)
        result.waypoints_reached = mission.active_index if mission else 0
        result.mission_time_s = float(mission.completed_at_s or 0.0) if mission else 0.0
        result.message = message
        if canceled:
            goal.canceled()
        elif aborted:
            goal.abort()
        else:
            goal.succeed()
        done.set_result(result)

    # ---- the tick -------------------------------------------------------------------------------
    def on_odom(self, data: bytes) -> None:
        decoded = self.diag.decoded(m.odom_from_bytes, data, topics.ODOM.name)
        if decoded is None:
            return
        odom_stamp, measured, problem = decoded
        if self.lockstep and self.answers.repeat(odom_stamp):
            return
        t_s = self.run_time.seconds(odom_stamp)
        if self.pending_params is not None:
            self.params, self.pending_params = self.pending_params, None
        meas = measured if problem is None else None
        if problem is not None:  # the tick is still answered, with the last reference
            self.diag.ignored(f'ignored odom: {problem}; holding the last reference')
        if meas is not None:
            self.last_yaw = meas.yaw_rad
            self.position = (meas.north_m, meas.east_m)
            self.update_mission(meas, t_s)
        stamp = odom_stamp if self.lockstep else self.get_clock().now().nanoseconds
        yaw_ref, rate_ref, status = self.reference(meas, t_s, stamp)
        self.answers.send(stamp, self.ref_pub, wire.encode_heading_reference(
            stamp, frames.ned_yaw_to_enu_yaw(yaw_ref), -rate_ref, m.WORLD_FRAME))
        self.answers.send(stamp, self.status_pub, self.status_bytes(status))
        if self.goal is not None:
            self.goal_tick(status)

    def update_mission(self, meas: m.Measurement, t_s: float) -> None:
        if self.hold_yaw is None:
            self.hold_yaw = meas.yaw_rad
        if self.pending_clear:
            self.pending_clear = False
            self.mission = None
            self.hold_yaw = meas.yaw_rad
            self.diag.set(0, 'idle: mission ended by an empty path')
        if self.pending_path is not None:
            try:  # a path that came before the first odom: its range from here
                validate_waypoints(self.pending_path, self.params.acceptance_radius_m,
                                   self.position)
            except RoboSalmonError as exc:
                self.pending_path = None
                self.reject(str(exc), topics.WAYPOINTS.name, self.pending_stamp_ns)
                return
            self.mission = start_mission(self.pending_path, meas.north_m, meas.east_m,
                                         meas.yaw_rad)
            self.mission_start_s = t_s
            self.pending_path = None
            self.queued_answers = []
            self.diag.set(0, 'mission active', waypoints=len(self.mission.waypoints))

    def reference(self, meas: m.Measurement | None, t_s: float, stamp_ns: int
                  ) -> tuple[float, float, wire.GuidanceStatusWire]:
        """(NED yaw reference, rad; yaw-rate reference, rad/s; status stamped ``stamp_ns``) of
        this tick; without a usable measurement, the last reference."""
        hold = self.hold_yaw if self.hold_yaw is not None else 0.0
        if self.mission is None or meas is None:
            if self.mission is not None:
                return (self.mission.last_yaw_ref_rad, 0.0,
                        self.status(self.state_code(), stamp_ns=stamp_ns))
            yaw = schedule_value(self.steps, t_s, hold)
            return yaw, 0.0, self.status(int(GuidanceStatus.STATE_IDLE), stamp_ns=stamp_ns)
        was_active = self.mission.mission_state == STATE_ACTIVE
        self.mission, out = guidance_step(
            self.params, self.mission, meas.north_m, meas.east_m, t_s, self.dt,
            meas.north_rate_m_s, meas.east_rate_m_s)
        if was_active and out.mission_state == STATE_COMPLETED:
            self.get_logger().info(
                f'mission completed {t_s - self.mission_start_s:.2f} s after it began'
                + (f' (sim time {t_s:.2f} s)' if self.lockstep else ''))
            self.diag.set(0, 'mission completed')
        status = self.status(self.state_code(), out.distance_m, out.cross_track_m,
                             stamp_ns=stamp_ns)
        return out.yaw_ref_rad, out.yaw_rate_ref_rad_s, status

    def state_code(self) -> int:
        if self.mission is None:
            return int(GuidanceStatus.STATE_IDLE)
        if self.mission.mission_state == STATE_COMPLETED:
            return int(GuidanceStatus.STATE_COMPLETED)
        return int(GuidanceStatus.STATE_ACTIVE)

    def status(self, state: int, distance: float = 0.0, cross_track: float = 0.0,
               message: str = '', stamp_ns: int = 0) -> wire.GuidanceStatusWire:
        mission = self.mission
        return wire.GuidanceStatusWire(
            stamp_ns, '', state, self.params.law,
            mission.active_index if mission else 0,
            len(mission.waypoints) if mission else 0,
            float(distance), float(cross_track), message,
        )

    def publish_status(self, status: wire.GuidanceStatusWire) -> None:
        # (through the outbox: after the tick statuses a blocked writer still holds)
        self.answers.publish(self.status_pub, self.status_bytes(status))

    @staticmethod
    def status_bytes(status: wire.GuidanceStatusWire) -> bytes:
        return wire.encode_guidance_status(
            status.stamp_ns, status.state, status.law, status.active_index,
            status.waypoint_count, status.distance_m, status.cross_track_m, status.message,
            status.frame_id)

    def goal_tick(self, status: wire.GuidanceStatusWire) -> None:
        goal = self.goal
        if goal is None:
            return
        if goal.is_cancel_requested:
            self.mission = None
            self.hold_yaw = self.last_yaw
            self.finish_goal(canceled=True, message='canceled: holding the heading')
            return
        if status.state == GuidanceStatus.STATE_COMPLETED:
            self.finish_goal(message='all waypoints reached')
            return
        feedback = FollowWaypoints.Feedback(
            active_index=status.active_index, distance_remaining_m=status.distance_m,
            cross_track_m=status.cross_track_m)
        goal.publish_feedback(feedback)


def main(args: list[str] | None = None) -> int:
    return run_node(LosGuidance, args, kernels=(warmup.GUIDANCE, warmup.FRAMES))


if __name__ == '__main__':
    raise SystemExit(main())
