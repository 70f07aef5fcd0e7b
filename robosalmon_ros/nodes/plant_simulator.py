"""plant_simulator: the simulated vehicle and the time master of the simulated graph.

Lock-step (default): publishes ``odom`` for tick k (and ``/clock`` every ``clock_every_ticks``),
waits for ``tail/servo_setpoint`` (k) and, with ``use_current``, ``env/current`` (k), integrates
to k + 1, starts the next tick (``odom`` for k + 1 first: the other nodes work on it meanwhile)
and publishes ``tail/state`` and ``tail/wrench`` for tick k. Before
tick 0 it waits until its inputs have publishers and its outputs subscribers, and with
``start: on_request`` for the ``sim/start`` service. A tick that waits longer than
``stall_timeout_s`` (wall clock) is reported on /diagnostics naming the silent inputs.
With ``time_master: world`` (several fish in one world) the plant publishes no ``/clock``: it
says on ``sim/ready`` which tick it is ready to start and starts it when ``/world/tick`` (the
world_clock node) grants it, so that every plant's tick k runs before any plant's tick k + 1.
With ``time_master: own`` tick 0 waits while another node publishes ``/clock``.
Real time (``lockstep: false``): a wall-clock timer with the latest inputs. Hardware in the loop
(``servo_source: measured``, real time only): the arm is where ``tail/servo_measured`` (the
hardware bridge's pot) says, moving at its measured rate over the tick; a measurement older than
``servo_stale_ms`` holds the arm still, with a WARN.
"""

import math
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSCompatibility, qos_check_compatible
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from robosalmon_ros.board.bridge import GLITCH_RATE_FACTOR
from robosalmon_ros.core import warmup
from robosalmon_ros.core.current import MAX_CURRENT_SPEED_M_S
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.plant import (
    PlantState,
    build_plant_model,
    check_servo_step,
    initial_state,
    plant_outputs,
    plant_step,
    substeps,
    with_measured_servo,
)
from robosalmon_ros.core.scenario import servo_from_section, vehicle_from_model
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.parameters import scenario_section
from robosalmon_ros.interface.robot import joint_names, urdf_text
from robosalmon_ros.runtime.diagnostics import UNKNOWN_NODE, Diagnostics
from robosalmon_ros.runtime.endpoints import (
    advertise,
    is_own_endpoint,
    node_names,
    subscribe,
    unmatched,
)
from robosalmon_ros.runtime.lifecycle import run_node
from robosalmon_ros.runtime.outbox import Outbox
from robosalmon_ros.runtime.parameters import ParamTable, StartupError
from robosalmon_ros.runtime.ticks import (
    MAX_TICKS_AHEAD,
    ns_stamp,
    steady_clock,
    tick_ns,
    tick_of,
    wall_seconds,
)
from robosalmon_ros.runtime.view import VehicleView

ODOM_TYPE = 'nav_msgs/msg/Odometry'
# real time: a late timer callback makes up at most this many missed ticks (a longer stall is
# not replayed; the body's time then falls behind the wall clock, and a WARN says so)
CATCH_UP_TICKS_MAX = 50
# wall seconds between sendings of odom(0) while tick 0's inputs are missing
TICK0_RESEND_S = 1.0
# wall seconds between sendings of sim/ready while the world clock has not granted the tick:
# a clock that forgot it (it held the grants while a stray wrote this plant's sim/ready, or it
# was started again) hears it again
READY_RESEND_S = 1.0
CLOCK_RIVAL = 'is published by'  # what tick 0 waits for while another node has /clock


class PlantSimulator(Node):
    """The RoboSalmon plant: servo, tendon tail, Lighthill thrust, 6-DOF body with current."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('plant_simulator', **kwargs)
        self.table = ParamTable(self, 'plant_simulator', on_change=self.on_params)
        p = self.table.values()
        self.clock_every_ticks = int(p['clock_every_ticks'])
        try:
            servo = servo_from_section(scenario_section('plant_simulator', p, 'servo'))
            vehicle = vehicle_from_model(scenario_section('plant_simulator', p, 'model'))
            self.tick_s = 1.0 / p['tick_hz']
            self.n_sub = substeps(self.tick_s, p['dt_s'])
            check_servo_step(servo, p['dt_s'])
        except RoboSalmonError as exc:
            raise StartupError(str(exc)) from None
        self.max_setpoint_rad = vehicle.max_servo_angle_rad
        # HIL: the bridge's bound on a measured rate (a faster one is a pot glitch)
        self.max_measured_rate_rad_s = GLITCH_RATE_FACTOR * servo.no_load_speed_rad_s
        self.clamped_setpoints = 0
        self.hil = p['servo_source'] == 'measured'
        if self.hil and p['lockstep']:
            raise StartupError('servo_source measured (HIL) needs lockstep false: the real '
                               'servo runs in real time')
        self.world = p['time_master'] == 'world'
        if self.world and not p['lockstep']:
            raise StartupError('time_master world needs lockstep true: the world clock grants '
                               'lock-step ticks')
        self.model = build_plant_model(vehicle, servo, p['model.thrust'],
                                       prescribed_servo=self.hil)
        self.state = initial_state(
            p['initial.north_m'], p['initial.east_m'], math.radians(p['initial.yaw_deg']),
            p['initial.u_m_s'],
        )
        # load the compiled kernels now, not inside tick 0 (a cache load takes ~0.3 s)
        plant_outputs(self.model, self.state, 0.0, np.zeros(3))
        plant_step(self.model, self.state, 0.0, np.zeros(3), self.tick_s, self.n_sub)
        self.tick_len_ns = tick_ns(p['tick_hz'])
        self.lockstep = bool(p['lockstep'])
        self.use_current = bool(p['use_current'])
        self.k = 0
        self.started = False
        self.last_tick_ns: int | None = None  # real time: the wall stamp of the last tick
        self.start_requested = p['start'] == 'auto'
        self.setpoints: dict[int, float] = {}
        self.currents: dict[int, np.ndarray] = {}
        self.latest_setpoint = 0.0
        self.latest_current = np.zeros(3)
        self.waiting_since = 0.0
        self.resent_at = 0.0
        self.resends = 0
        self.matched_since: float | None = None
        self.stalled = False
        self.odom_pub = advertise(self, topics.ODOM)
        self.state_pub = advertise(self, topics.TAIL_STATE)
        self.wrench_pub = advertise(self, topics.TAIL_WRENCH)
        # several fish: the world clock publishes the one /clock
        self.clock_pub = None if self.world else advertise(self, topics.CLOCK)
        self.granted = -1  # the last tick the world clock granted
        self.waiting_grant = False
        if self.world:
            self.ready_pub = advertise(self, topics.TICK_READY)
            self.grant_sub = subscribe(self, topics.WORLD_TICK, self.on_grant, raw=True)
        # the tick's messages travel serialized (see interface/wire.py)
        self.setpoint_sub = subscribe(self, topics.SERVO_SETPOINT, self.on_setpoint, raw=True)
        self.current_sub = subscribe(self, topics.CURRENT, self.on_current, raw=True)
        self.measured: tuple[int, float, float] | None = None  # (wall ns, angle, rate)
        self.hil_rate_rad_s = 0.0
        if self.hil:
            subscribe(self, topics.SERVO_MEASURED, self.on_measured, raw=True)
        self.create_service(Trigger, topics.SIM_START.name, self.on_start)
        self.view = VehicleView(self, urdf_text(vehicle, servo), joint_names(vehicle),
                                p['acceptance_radius_m'], self.lockstep)
        self.diag = Diagnostics(self)
        self.diag.set(0, 'waiting for peers before tick 0', tick=0)
        # every output goes through it: a reader that does not take its messages holds the
        # tick (and is named) instead of killing the plant
        self.outbox = Outbox(self, self.diag, self.lockstep,
                             stall_s=lambda: self.table.value('stall_timeout_s'),
                             on_sent=self.on_sent)
        wall = steady_clock()
        if self.lockstep:
            self.barrier = self.create_timer(0.02, self.check_barrier, clock=wall)
            self.create_timer(0.1, self.check_stall, clock=wall)
            if self.world:
                self.create_timer(1.0, self.check_world, clock=wall)
        else:
            self.barrier = self.create_timer(self.tick_s, self.realtime_tick, clock=wall)

    def on_params(self, changed: dict[str, Any]) -> str | None:
        # read every tick: kept here, not looked up in the parameter table each time
        self.clock_every_ticks = int(changed.get('clock_every_ticks', self.clock_every_ticks))
        return None

    # ---- lock-step ------------------------------------------------------------------------------
    def silent_inputs(self) -> list[str]:
        if self.waiting_grant:  # tick k has not started: its inputs cannot have come
            return [f'{topics.WORLD_TICK.name} (the world clock)']
        names = []
        if self.k not in self.setpoints:
            names.append(topics.SERVO_SETPOINT.name)
        if self.use_current and self.k not in self.currents:
            names.append(topics.CURRENT.name)
        return names

    def unmatched_peers(self) -> list[str]:
        """What tick 0 still waits for: empty when its whole dataflow is matched.

        The plant's own inputs need a matched publisher. odom needs every reader the graph
        shows that can match it matched, and at least ``min_odom_subscribers``: a recorder or a
        probe must not stand in for a lock-step reader. The tick's inner links (guidance to
        controller to driver) cannot be matched from here; they must at least be in the graph,
        and the hold in check_barrier gives their ends time to match.
        """
        missing: list[str] = []
        if not self.world:  # first: a long status is cut short at its end
            infos = [info for info in self.get_publishers_info_by_topic(topics.CLOCK.name)
                     if not is_own_endpoint(self, info)]
            if infos:  # two clocks would interleave: several fish share one world clock
                names = node_names(infos)
                fish = any(i.node_name in ('plant_simulator', 'world_clock') for i in infos)
                missing.append(f'{topics.CLOCK.name} {CLOCK_RIVAL} {names} too' + (
                    ' (several fish: time_master world and a world_clock node)' if fish
                    else ''))
        inputs = [(topics.SERVO_SETPOINT.name, self.setpoint_sub)]
        if self.use_current:
            inputs.append((topics.CURRENT.name, self.current_sub))
        if self.world:
            inputs.append((topics.WORLD_TICK.name, self.grant_sub))
            rivals = self.grant_rivals()
            if rivals:
                missing.insert(0, rivals)
            if self.ready_pub.get_subscription_count() < 1:
                missing.append(f'{topics.TICK_READY.name} (no world clock matched)')
        for topic, sub in inputs:
            if sub.get_publisher_count() < 1:
                missing.append(f'{topic} (no matched publisher)')
        readers = self.odom_readers()
        if readers is None:
            missing.append("odom (the plant's own writer is not in the graph yet)")
        else:
            matched = self.odom_pub.get_subscription_count()
            needed = max(1, self.table.value('min_odom_subscribers'), readers)
            if matched < needed:
                missing.append(f'odom ({matched}/{needed} subscribers matched)')
        missing += unmatched(self, ((topic.name, 1, 1) for topic in (
            topics.HEADING_REFERENCE, topics.TAIL_COMMAND)))
        return missing

    def odom_readers(self) -> int | None:
        """odom readers in the graph that can match the plant's writer: of its type, with a
        compatible QoS (a transient-local reader never matches a volatile writer); None while
        the writer itself is not in the graph (its QoS as the graph reports it is compared, so
        that both sides' defaults are spelled the same way)."""
        mine = [info for info in self.get_publishers_info_by_topic(topics.ODOM.name)
                if is_own_endpoint(self, info)]
        if not mine:
            return None
        return sum(1 for info in self.get_subscriptions_info_by_topic(topics.ODOM.name)
                   if info.topic_type == ODOM_TYPE and qos_check_compatible(
                       mine[0].qos_profile, info.qos_profile)[0] != QoSCompatibility.ERROR)

    def check_barrier(self) -> None:
        missing = self.unmatched_peers()
        if missing:
            waiting = f'waiting for peers before tick 0: {", ".join(missing)}'
        else:
            waiting = 'peers matched' + ('' if self.start_requested else '; waiting for sim/start')
        if waiting != self.diag.message:
            # another clock is somebody's mistake (a second fish of its own time): a WARN
            self.diag.set(1 if any(CLOCK_RIVAL in m for m in missing) else 0, waiting, tick=0)
        if missing or not self.start_requested:
            self.matched_since = None
            return
        # matched here is not yet matched everywhere: hold the condition a moment
        if self.matched_since is None:
            self.matched_since = wall_seconds()
        if wall_seconds() - self.matched_since < 0.5:
            return
        self.barrier.cancel()
        self.started = True
        self.diag.set(0, 'running', tick=0)
        self.get_logger().info('peers matched: starting at tick 0')
        self.publish_tick()

    def on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.start_requested = True
        response.success = True
        response.message = 'started' if self.started else 'starting once peers are matched'
        return response

    def publish_tick(self) -> None:
        """Start tick k, then advance if its inputs are already here."""
        self.start_tick()
        self.try_advance()

    def start_tick(self) -> None:
        """odom (and /clock) of tick k; with a world clock, once it grants tick k."""
        if self.world and self.granted < self.k:
            self.waiting_grant = True
            self.waiting_since = wall_seconds()
            self.outbox.publish(self.ready_pub,
                                Clock(clock=ns_stamp(self.k * self.tick_len_ns)))
            return
        self.publish_odom()

    def on_grant(self, data: bytes) -> None:
        stamp = self.diag.decoded(wire.stamp_of, data, topics.WORLD_TICK.name)
        if stamp is None:
            return
        k = tick_of(stamp, self.tick_len_ns)
        # the world clock grants the tick every plant waits for, and never one beyond: any
        # other is a stray publisher's (or an old one again), and taking it would leave the
        # lock-step
        if k < self.k or k == self.granted:
            return  # a grant it has had (a latched one again)
        if k > self.k or not self.waiting_grant:
            self.diag.ignored(f'ignored a {topics.WORLD_TICK.name} grant of tick {k}: this '
                              f'plant is at tick {self.k}'
                              + ('' if self.waiting_grant else ', not yet ready for it'))
            return
        self.granted = k
        if self.waiting_grant:
            self.waiting_grant = False
            if self.diag.message.startswith('waiting for the world clock'):
                self.diag.set(0, 'running')
            self.publish_odom()
            self.try_advance()

    def publish_odom(self) -> None:
        stamp = self.k * self.tick_len_ns
        if self.clock_pub is not None and self.k % self.clock_every_ticks == 0:
            self.outbox.publish(self.clock_pub, Clock(clock=ns_stamp(stamp)))
        self.outbox.publish(self.odom_pub, m.odometry_bytes(self.state.x, stamp))
        self.waiting_since = wall_seconds()

    def on_sent(self) -> None:
        """The messages held by a reader that did not take them went out: the tick's wait for
        its inputs starts now."""
        self.waiting_since = wall_seconds()

    def on_setpoint(self, data: bytes) -> None:
        decoded = self.diag.decoded(m.setpoint_from_bytes, data, topics.SERVO_SETPOINT.name)
        if decoded is None:
            return
        stamp, angle = decoded
        if not math.isfinite(angle):
            # held for its tick, so that the lock-step goes on
            self.diag.ignored('ignored a non-finite setpoint; holding the last one')
            self.keep_input(self.setpoints, stamp, self.latest_setpoint)
            return
        limit = self.max_setpoint_rad
        if abs(angle) > limit:
            # a second publisher, or a driver with other limits: the servo cannot go there
            self.clamped_setpoints += 1
            self.diag.ignored(f"clamped a tail/servo_setpoint of {angle:.4g} rad to the servo's "
                              f'travel (+-{limit:.4g} rad)',
                              clamped_setpoints=self.clamped_setpoints)
            angle = math.copysign(limit, angle)
        else:
            self.diag.clear_warning('clamped a tail/servo_setpoint', 'ignored a non-finite set')
        self.latest_setpoint = angle
        self.keep_input(self.setpoints, stamp, angle)

    def on_measured(self, data: bytes) -> None:
        decoded = self.diag.decoded(wire.decode_joint_state, data, topics.SERVO_MEASURED.name)
        if decoded is None:
            return
        try:
            angle, rate = m.servo_from_joint_state(decoded)
        except RoboSalmonError as exc:
            self.diag.ignored(f'ignored tail/servo_measured: {exc}')
            return
        if not (math.isfinite(angle) and math.isfinite(rate)):
            self.diag.ignored('ignored a non-finite servo measurement; holding the last one')
            return
        if abs(rate) > self.max_measured_rate_rad_s:
            # a pot glitch the bridge let through: no servo moves like that
            self.diag.ignored(f'ignored a servo measurement at {rate:.4g} rad/s (the servo '
                              f'turns at most {self.max_measured_rate_rad_s:.4g} rad/s); holding '
                              'the last one')
            return
        self.diag.clear_warning('ignored a non-finite servo', 'ignored a servo measurement',
                                message='HIL: swimming with the measured servo')
        self.measured = (self.get_clock().now().nanoseconds, angle, rate)

    def on_current(self, data: bytes) -> None:
        decoded = self.diag.decoded(m.current_from_bytes, data, topics.CURRENT.name)
        if decoded is None:
            return
        stamp, current = decoded
        if not np.isfinite(current).all():
            self.diag.ignored('ignored a non-finite current; holding the last one')
            current = self.latest_current  # held for its tick, so that the lock-step goes on
        elif float(np.linalg.norm(current)) > MAX_CURRENT_SPEED_M_S:
            self.diag.ignored(f'ignored an env/current of {float(np.linalg.norm(current)):.4g} '
                              f'm/s (the model takes at most {MAX_CURRENT_SPEED_M_S:g} m/s); '
                              'holding the last one')
            current = self.latest_current
        else:
            self.diag.clear_warning('ignored a non-finite current', 'ignored an env/current')
        self.latest_current = current
        self.keep_input(self.currents, stamp, current)

    def keep_input(self, inputs: dict[int, Any], stamp_ns: int, value: Any) -> None:
        """Lock-step: keep an input under its tick (a late one is dropped) and advance when the
        tick is complete."""
        if self.lockstep:
            k = tick_of(stamp_ns, self.tick_len_ns)
            if k > self.k + MAX_TICKS_AHEAD:
                self.diag.ignored(f'ignored an input of tick {k}: {k - self.k} ticks ahead of '
                                  f'tick {self.k} (at most {MAX_TICKS_AHEAD})')
            elif k >= self.k:
                inputs[k] = value
                self.try_advance()

    def try_advance(self) -> None:
        """Lock-step: integrate tick k once its inputs are here, send odom(k + 1) at once (it
        starts the next tick in the other nodes), then report tick k."""
        while self.started and not self.silent_inputs():
            setpoint = self.setpoints.pop(self.k)
            current = self.currents.pop(self.k) if self.use_current else np.zeros(3)
            before = self.state
            if not self.integrate(setpoint, current):
                return
            self.start_tick()
            self.report(before, setpoint, current, (self.k - 1) * self.tick_len_ns)
            if self.stalled:
                self.stalled = False
                self.diag.set(0, 'running again')

    def integrate(self, setpoint: float, current: np.ndarray) -> bool:
        """Advance the state one tick (k to k + 1); False (and an ERROR) when the step would
        leave the finite numbers."""
        # HIL: the arm moves at the measured rate over the tick (prescribed-servo kernel)
        state = plant_step(self.model, self.state, setpoint, current, self.tick_s,
                           self.n_sub, self.hil_rate_rad_s)
        if not np.isfinite(state.x).all():
            # inputs are bounded, so this is the model's limit: hold the last finite state
            # (the tick does not advance) and say so; the node never exits on its input
            if not self.diag.message.startswith('the state diverged'):
                self.diag.set(2, f'the state diverged at tick {self.k + 1} (setpoint '
                              f'{setpoint:.4g} rad, current {np.round(current, 3).tolist()} '
                              'm/s); holding the last state')
            return False
        self.state = state
        self.k += 1
        self.diag.update(tick=self.k, sim_time_s=self.k * self.tick_s)
        if self.diag.message.startswith('the state diverged'):  # real time: new inputs helped
            self.diag.set(0, 'running')
        return True

    def report(self, state: PlantState, setpoint: float, current: np.ndarray, stamp: int
               ) -> None:
        """tail/state (and tail/wrench) of the tick stamped ``stamp`` (ns): the outputs at its
        start ``state`` with its inputs."""
        out = plant_outputs(self.model, state, setpoint, current, self.hil_rate_rad_s)
        self.outbox.publish(self.state_pub, m.tail_state_bytes(state.x, out, setpoint, stamp))
        self.view.update(stamp, float(state.x[0]), float(state.x[1]), out.joint_angles_rad)
        if self.wrench_pub.get_subscription_count() > 0:  # nobody in the default graph reads it
            self.outbox.publish(self.wrench_pub, m.wrench_message(out, ns_stamp(stamp)))

    def grant_rivals(self) -> str:
        """'' or what is wrong when more than one node grants the ticks."""
        infos = self.get_publishers_info_by_topic(topics.WORLD_TICK.name)
        # (a new endpoint's node is named a moment after it shows: said once it is)
        if len(infos) < 2 or any(i.node_name == UNKNOWN_NODE for i in infos):
            return ''
        return (f'{len(infos)} nodes grant {topics.WORLD_TICK.name} ({node_names(infos)}): '
                'one world clock keeps the fish in lock-step')

    def check_world(self) -> None:
        """Once a second, several fish: a second world clock is an ERROR at once (two
        granters would let the fish run apart); it clears when one is left."""
        rivals = self.grant_rivals()
        if rivals != self.diag.overlays.get('world_clock', (b'', ''))[1]:
            self.diag.overlay('world_clock', 2 if rivals else None, rivals)

    def check_stall(self) -> None:
        if not self.started or self.outbox.blocked:  # the outbox names what holds the tick
            return
        if self.diag.message.startswith('the state diverged'):  # the cause, not a stall
            return
        silent = self.silent_inputs()
        waited = wall_seconds() - self.waiting_since
        since_resent = wall_seconds() - self.resent_at
        if self.waiting_grant:
            if min(waited, since_resent) > READY_RESEND_S:
                self.resent_at = wall_seconds()
                self.outbox.publish(self.ready_pub,
                                    Clock(clock=ns_stamp(self.k * self.tick_len_ns)))
            # another fish is late: the world clock names it (ERROR); this plant only waits
            if waited > self.table.value('stall_timeout_s') and self.diag.level == b'\x00':
                self.diag.set(1, f'waiting for the world clock to grant tick {self.k} for '
                                 f'{waited:.1f} s (another fish is late?)')
            return
        # stalled or not: a node started late still gets tick 0
        if silent and self.k == 0 and min(waited, since_resent) > TICK0_RESEND_S:
            self.resend_tick0(silent, waited)
        if self.stalled:
            return
        if silent and waited > self.table.value('stall_timeout_s'):
            self.stalled = True
            self.diag.set(2, f'stalled at tick {self.k}: no {", ".join(silent)} for '
                             f'{waited:.1f} s', silent_inputs=','.join(silent))

    def resend_tick0(self, silent: list[str], waited_s: float) -> None:
        """odom(0) again: a peer whose link matched after the first one went out lost tick 0
        (the nodes answer a repeated tick with their held answer). Once tick 0 has gone round,
        every link of the loop has delivered, so no later tick can be lost this way."""
        self.resent_at = wall_seconds()
        self.resends += 1
        if self.resends in (1, 10) or self.resends % 100 == 0:  # not once a second for hours
            self.get_logger().info(
                f'tick 0: no {", ".join(silent)} after {waited_s:.1f} s (a peer matched '
                f'late?): sending odom of tick 0 again ({self.resends} so far)')
        self.outbox.publish(self.odom_pub, m.odometry_bytes(self.state.x, 0))

    # ---- real time ------------------------------------------------------------------------------
    def realtime_tick(self) -> None:
        if not self.started:  # (the HIL checks below may set a warning over it)
            self.diag.set(0, 'running in real time')
        self.started = True
        stamp = self.get_clock().now().nanoseconds
        if self.hil:
            self.apply_measured_servo(stamp)
        # a callback that ran late (a loaded host) skipped ticks: the body makes them up with
        # the latest inputs, so its time keeps to the wall clock (in HIL the servo does)
        if self.last_tick_ns is not None:
            missed = round((stamp - self.last_tick_ns) / (self.tick_s * 1e9)) - 1
            if missed > CATCH_UP_TICKS_MAX:
                self.diag.ignored(f'fell {missed * self.tick_s:.2f} s behind real time (the '
                                  f'host stalled); made up {CATCH_UP_TICKS_MAX} ticks')
            for _ in range(min(max(missed, 0), CATCH_UP_TICKS_MAX)):
                self.integrate(self.latest_setpoint, self.latest_current)
        self.last_tick_ns = stamp
        self.outbox.publish(self.odom_pub, m.odometry_bytes(self.state.x, stamp))
        self.report(self.state, self.latest_setpoint, self.latest_current, stamp)
        self.integrate(self.latest_setpoint, self.latest_current)
        if self.clock_pub is not None:
            self.outbox.publish(self.clock_pub, Clock(clock=ns_stamp(stamp)))

    def apply_measured_servo(self, now_ns: int) -> None:
        """HIL: the arm where the real servo is; without a fresh measurement the arm holds
        still (rate 0) and the status says so."""
        self.hil_rate_rad_s = 0.0
        if self.measured is None:
            self.state = with_measured_servo(self.state, self.state.servo_rad, 0.0)
            self.diag.set(1, 'HIL: no tail/servo_measured yet; the arm holds still')
            return
        received_ns, angle, rate = self.measured
        age_ms = (now_ns - received_ns) / 1e6
        if age_ms > self.table.value('servo_stale_ms'):
            self.state = with_measured_servo(self.state, angle, 0.0)
            self.diag.set(1, f'HIL: the servo measurement is {age_ms:.0f} ms old; the arm holds')
            return
        self.state = with_measured_servo(self.state, angle, rate)
        self.hil_rate_rad_s = rate
        if self.diag.level != b'\x00':
            self.diag.set(0, 'HIL: swimming with the measured servo')


def main(args: list[str] | None = None) -> int:
    return run_node(PlantSimulator, args, kernels=(warmup.PLANT, warmup.FRAMES))


if __name__ == '__main__':
    raise SystemExit(main())
