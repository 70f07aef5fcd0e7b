"""world_clock: the one time master of several simulated fish in lock-step.

Each plant of ``vehicles`` runs with ``time_master: world``: it publishes ``<ns>/sim/ready``
(stamped with the tick it has integrated up to) and starts that tick (its ``odom``) only once
``/world/tick`` grants it. The world clock grants tick k when every plant is ready for tick k,
so every vehicle's tick k runs before any vehicle's tick k + 1, and it alone publishes
``/clock`` (every ``clock_every_ticks``). Its stamps are sim time; it reads no clock but the wall
clock of its stall check: a plant not ready ``stall_timeout_s`` after the others is an ERROR
naming it. Before tick 0 the plants' start-ups differ (each waits for its own peers to match,
which a loaded machine can take many seconds to do): a plant late by ``stall_timeout_s`` is a
WARN naming it, by ``startup_timeout_s`` an ERROR.

One plant writes each ``<ns>/sim/ready``: while the graph shows a second writer there (a stray
node, a second plant), no tick is granted and the status is an ERROR naming the writers (with
host and pid, from their statuses), so the mission fails at once instead of letting one fish
run ahead on another's readiness. Whose readiness came meanwhile nobody can tell (this rclpy's
events executor gives no writer with a message), so it is forgotten when the stray goes; a
plant waiting for a grant says its readiness again every second (plant_simulator), and the
grants go on from there.
"""

import dataclasses
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.schema import absolute_namespace
from robosalmon_ros.runtime.diagnostics import (
    GRAPH_CHECK_S,
    UNKNOWN_NODE,
    Diagnostics,
    Whereabouts,
)
from robosalmon_ros.runtime.endpoints import advertise, is_own_endpoint, node_names, subscribe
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


class WorldClock(Node):
    """Grants the ticks of several plants (``time_master: world``) in lock-step."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('world_clock', **kwargs)
        self.table = ParamTable(self, 'world_clock')
        p = self.table.values()
        # (a name that is no namespace: a ScenarioError, said as a start-up error by run_node)
        vehicles = [absolute_namespace('vehicles', str(ns)) for ns in p['vehicles']]
        if '/' in vehicles:
            raise StartupError('vehicles: each plant runs in a namespace of its own, not /')
        if not vehicles:
            raise StartupError("vehicles: name the plants' namespaces (e.g. "
                               "\"['/fish1', '/fish2']\")")
        if len(set(vehicles)) != len(vehicles):
            raise StartupError(f'vehicles: a namespace is named twice ({", ".join(vehicles)})')
        self.vehicles = vehicles
        self.tick_len_ns = tick_ns(p['tick_hz'])
        self.clock_every_ticks = int(p['clock_every_ticks'])
        self.ready: dict[str, int] = {}  # namespace -> the tick its plant is ready to start
        # the namespaces whose sim/ready shows more than one writer, with the writers named
        # (no grant while there is any)
        self.rival_writers: dict[str, str] = {}
        self.ready_topics = {ns: f'{ns.rstrip("/")}/{topics.TICK_READY.name}'
                             for ns in vehicles}
        self.granted = -1
        self.granted_at = wall_seconds()
        self.stalled = False
        self.clock_pub = advertise(self, topics.CLOCK)
        self.tick_pub = advertise(self, topics.WORLD_TICK)
        for ns in vehicles:
            ready = dataclasses.replace(topics.TICK_READY, name=self.ready_topics[ns])
            subscribe(self, ready, self.ready_sink(ns), raw=True)
        self.diag = Diagnostics(self)
        self.whereabouts = Whereabouts(self)
        self.outbox = Outbox(self, self.diag, True,
                             stall_s=lambda: self.table.value('stall_timeout_s'))
        self.diag.set(0, f'waiting for {len(vehicles)} plants to be ready for tick 0: '
                         f'{", ".join(vehicles)}', tick=0)
        self.first_ready_at: float | None = None  # before tick 0: when a plant was first ready
        self.late_named: list[str] = []  # before tick 0: the plants the WARN names
        self.create_timer(0.1, self.check_stall, clock=steady_clock())
        self.create_timer(1.0, self.check_rivals, clock=steady_clock())
        self.create_timer(GRAPH_CHECK_S, self.check_ready_writers, clock=steady_clock())

    def ready_sink(self, ns: str) -> Any:
        def on_ready(data: bytes) -> None:
            stamp = self.diag.decoded(wire.stamp_of, data, f'{ns}/{topics.TICK_READY.name}')
            if stamp is None:
                return
            k = tick_of(stamp, self.tick_len_ns)
            if k > self.granted + 1 + MAX_TICKS_AHEAD or k < 0:
                self.diag.ignored(f'ignored {ns} ready for tick {k}: tick {self.granted + 1} '
                                  'is the next')
                return
            if ns in self.rival_writers:
                return  # whose readiness it is, nobody can tell
            # a plant started again says tick 0 again: it is behind, and the world waits
            self.ready[ns] = k
            if self.first_ready_at is None:
                self.first_ready_at = wall_seconds()
            self.grant()
        return on_ready

    def check_ready_writers(self) -> None:
        """A second writer of a plant's sim/ready holds every grant, an ERROR naming the
        writers; once one writer is left, the plant's next readiness counts."""
        changed = False
        for ns, topic in self.ready_topics.items():
            infos = self.get_publishers_info_by_topic(topic)
            if len(infos) > 1:
                text = f'{topic} ({self.whereabouts.names(infos)})'
                changed |= self.rival_writers.get(ns) != text
                self.rival_writers[ns] = text
            elif ns in self.rival_writers:
                del self.rival_writers[ns]
                changed = True
                self.ready.pop(ns, None)  # perhaps the stray's: the plant says it again
        if not changed:
            return
        if self.rival_writers:
            self.diag.overlay('ready_writers', 2, (
                'more than one writer of ' + '; '.join(self.rival_writers.values())
                + ': one plant per vehicle says when it is ready; no tick is granted while '
                'there are more'))
        else:
            self.diag.overlay('ready_writers', None)
            self.grant()

    def grant(self) -> None:
        if len(self.ready) < len(self.vehicles) or self.rival_writers:
            return
        k = min(self.ready.values())
        if k <= self.granted:
            return
        first = self.granted < 0
        self.granted = k
        self.granted_at = wall_seconds()
        stamp = k * self.tick_len_ns
        if k % self.clock_every_ticks == 0:
            self.outbox.publish(self.clock_pub, Clock(clock=ns_stamp(stamp)))
        self.outbox.publish(self.tick_pub, Clock(clock=ns_stamp(stamp)))
        self.diag.update(tick=k, sim_time_s=stamp * 1e-9)
        if first or self.stalled:
            self.stalled = False
            self.diag.set(0, f'running {len(self.vehicles)} plants in lock-step',
                          stalled_vehicles='')
            if first:
                spread = '' if self.first_ready_at is None else (
                    f' ({self.granted_at - self.first_ready_at:.1f} s after the first)')
                self.get_logger().info(f'every plant is ready{spread}: granting tick {k}')

    def behind(self) -> list[str]:
        """The plants not yet ready for the next tick."""
        return [ns for ns in self.vehicles if self.ready.get(ns, -1) <= self.granted]

    def check_rivals(self) -> None:
        """Another node granting ticks (a second world clock) would let the fish run apart: an
        ERROR at once, naming it; it clears when it goes."""
        infos = self.get_publishers_info_by_topic(topics.WORLD_TICK.name)
        if any(i.node_name == UNKNOWN_NODE for i in infos):
            return  # a new endpoint whose node the graph names a moment later
        others = [i for i in infos if not is_own_endpoint(self, i)]
        text = (f'{topics.WORLD_TICK.name} is granted by {node_names(others)} too: one world '
                'clock keeps the fish in lock-step') if others else ''
        if text != self.diag.overlays.get('rival', (b'', ''))[1]:
            self.diag.overlay('rival', 2 if others else None, text)

    def check_stall(self) -> None:
        if self.stalled:
            return
        timeout = self.table.value('stall_timeout_s')
        if self.granted < 0:
            # before tick 0 each plant waits for its peers and sim/start (the mission's start
            # calls every plant at once): a late one is named, and an ERROR once it is later
            # than any start-up should be
            if self.first_ready_at is None:
                return
            late = self.behind()
            waited = wall_seconds() - self.first_ready_at
            startup = self.table.value('startup_timeout_s')
            if late and waited > startup:
                self.stalled = True
                self.diag.set(2, f'stalled before tick 0: {", ".join(late)} not ready '
                                 f'{waited:.1f} s after the first plant',
                              stalled_vehicles=','.join(late))
            elif late and waited > timeout and (
                    late != self.late_named or self.diag.level == DiagnosticStatus.OK):
                # (said again when the plants change, or when a passing WARN took its place)
                self.late_named = late
                self.diag.set(1, f'waiting for {", ".join(late)} to be ready for tick 0: '
                                 f'more than {timeout:.1f} s after the first plant (an ERROR '
                                 f'after {startup:.1f} s)', stalled_vehicles=','.join(late))
            return
        late = self.behind()
        waited = wall_seconds() - self.granted_at
        if late and waited > timeout:
            self.stalled = True
            self.diag.set(2, f'stalled at tick {self.granted + 1}: no {topics.TICK_READY.name} '
                             f'from {", ".join(late)} for {waited:.1f} s',
                          stalled_vehicles=','.join(late))


def main(args: list[str] | None = None) -> int:
    return run_node(WorldClock, args)


if __name__ == '__main__':
    raise SystemExit(main())
