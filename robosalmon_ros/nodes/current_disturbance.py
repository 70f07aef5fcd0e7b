"""current_disturbance: constant or Gauss-Markov ocean current on ``env/current``.

Lock-step: answers each tick of the plant (the stamp of ``odom`` k) with the current of tick k,
which depends only on the seed and k (counter-based noise), so any process gives the same value.
Real time: a wall-clock timer at the tick rate. TwistStamped in ``map`` (ENU), linear part only.
"""

from typing import Any

from rclpy.node import Node

from robosalmon_ros.core import warmup
from robosalmon_ros.core.current import (
    CurrentState,
    current_advance,
    current_ned,
    current_params_from_config,
    current_start,
)
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.scenario import MAX_TICKS
from robosalmon_ros.interface import messages as m
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.runtime.diagnostics import Diagnostics
from robosalmon_ros.runtime.endpoints import advertise, subscribe
from robosalmon_ros.runtime.lifecycle import run_node
from robosalmon_ros.runtime.outbox import Outbox
from robosalmon_ros.runtime.parameters import ParamTable, StartupError
from robosalmon_ros.runtime.ticks import MAX_TICKS_AHEAD, steady_clock, tick_ns, tick_of


class CurrentDisturbance(Node):
    """Ocean current for the plant (model.md §7)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('current_disturbance', **kwargs)
        self.table = ParamTable(self, 'current_disturbance')
        p = self.table.values()
        try:
            self.params = current_params_from_config(p)
        except RoboSalmonError as exc:
            raise StartupError(str(exc)) from None
        self.dt = 1.0 / p['tick_hz']
        self.tick_len_ns = tick_ns(p['tick_hz'])
        self.state: CurrentState = current_start(self.params)
        self.pub = advertise(self, topics.CURRENT)
        self.diag = Diagnostics(self)
        self.outbox = Outbox(self, self.diag, bool(p['lockstep']))
        self.diag.set(0, f'{self.params.model} current')
        if p['lockstep']:
            # only the stamp is needed: a raw subscription skips decoding the whole Odometry
            subscribe(self, topics.ODOM, self.on_odom, raw=True)
        else:
            self.create_timer(self.dt, self.realtime_tick, clock=steady_clock())

    def on_odom(self, data: bytes) -> None:
        stamp = self.diag.decoded(wire.stamp_of, data, topics.ODOM.name)
        if stamp is None:
            return
        k = tick_of(stamp, self.tick_len_ns)
        if k < self.state.index:
            self.diag.ignored(f'ignored odom of tick {k}: it came after tick {self.state.index}')
            return
        # the process is stepped tick by tick: a stamp from far ahead (a garbage stamp) would
        # keep the node stepping for hours. The first odom may be far on (a node that joins a
        # running graph catches up), within the longest run there is
        ahead = MAX_TICKS if self.state.index == 0 else MAX_TICKS_AHEAD
        if k - self.state.index > ahead:
            self.diag.ignored(f'ignored odom of tick {k}: {k - self.state.index} ticks ahead of '
                              f'tick {self.state.index} (at most {ahead})')
            return
        while self.state.index < k:
            self.state = current_advance(self.params, self.state, self.dt)
        self.publish(stamp)

    def realtime_tick(self) -> None:
        self.publish(self.get_clock().now().nanoseconds)
        self.state = current_advance(self.params, self.state, self.dt)

    def publish(self, stamp_ns: int) -> None:
        self.outbox.publish(self.pub, m.current_bytes(current_ned(self.params, self.state),
                                                      stamp_ns))
        self.diag.update(speed_m_s=self.state.speed_m_s, tick=self.state.index)


def main(args: list[str] | None = None) -> int:
    return run_node(CurrentDisturbance, args, kernels=(warmup.CURRENT,))


if __name__ == '__main__':
    raise SystemExit(main())
