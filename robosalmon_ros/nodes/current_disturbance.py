"""current_disturbance: constant or Gauss-Markov ocean current on ``env/current``.

Lock-step: answers each tick of the plant (the stamp of ``odom`` k) with the current of tick k,
which depends only on the seed and k (counter-based noise), so any process gives the same value.
Real time: a wall-clock timer at the tick rate. TwistStamped in ``map`` (ENU), linear part only.
"""

from typing import Any

from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node

from robosalmon_ros.core.current import (
    CURRENT_MODELS,
    CurrentState,
    current_advance,
    current_ned,
    current_params_from_config,
    current_start,
)
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.nodes import messages as m
from robosalmon_ros.nodes import wire
from robosalmon_ros.nodes.common import (
    STREAM_QOS,
    Diagnostics,
    Param,
    ParamTable,
    StartupError,
    run_node,
    steady_clock,
    tick_ns,
)

PARAMS = (
    Param('tick_hz', 50.0, 'tick rate, Hz', 1.0, 1000.0, read_only=True),
    Param('lockstep', True, "answer the plant's ticks (sim) instead of a wall-clock timer",
          read_only=True),
    Param('model', 'none', 'current model', choices=CURRENT_MODELS, read_only=True),
    Param('speed_m_s', 0.0, 'mean current speed, m/s', 0.0, 5.0, read_only=True),
    Param('direction_deg', 0.0, 'direction the water moves towards, from north, deg',
          -360.0, 360.0, read_only=True),
    Param('vertical_deg', 0.0, 'angle of attack of the current (3-D), deg', -90.0, 90.0,
          read_only=True),
    Param('mu', 0.05, 'speed process mean reversion, 1/s', 0.0, 10.0, read_only=True),
    Param('sigma', 0.0, 'speed process noise intensity, m/s/sqrt(s)', 0.0, 5.0, read_only=True),
    Param('direction_mu', 0.05, 'direction process mean reversion, 1/s', 0.0, 10.0,
          read_only=True),
    Param('direction_sigma_deg', 0.0, 'direction noise intensity, deg/sqrt(s)', 0.0, 90.0,
          read_only=True),
    Param('speed_min_m_s', 0.0, 'lower speed bound, m/s', 0.0, 5.0, read_only=True),
    Param('speed_max_m_s', -1.0, 'upper speed bound, m/s (-1: none)', -1.0, 10.0,
          read_only=True),
    Param('seed', 1, 'noise seed', 0, 2**31 - 1, read_only=True),
)


class CurrentDisturbance(Node):
    """Ocean current for the plant (model.md §7)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('current_disturbance', **kwargs)
        self.table = ParamTable(self, PARAMS)
        p = self.table.values()
        try:
            self.params = current_params_from_config(p)
        except RoboSalmonError as exc:
            raise StartupError(str(exc)) from None
        self.dt = 1.0 / p['tick_hz']
        self.tick_len_ns = tick_ns(p['tick_hz'])
        self.state: CurrentState = current_start(self.params)
        self.pub = self.create_publisher(TwistStamped, 'env/current', STREAM_QOS)
        self.diag = Diagnostics(self)
        self.diag.set(0, f'{self.params.model} current')
        if p['lockstep']:
            # only the stamp is needed: a raw subscription skips decoding the whole Odometry
            self.create_subscription(Odometry, 'odom', self.on_odom, STREAM_QOS, raw=True)
        else:
            self.create_timer(self.dt, self.realtime_tick, clock=steady_clock())

    def on_odom(self, data: bytes) -> None:
        stamp = self.diag.decoded(wire.stamp_of, data, 'odom')
        if stamp is None:
            return
        k = round(stamp / self.tick_len_ns)
        if k < self.state.index:
            self.diag.set(1, f'odom of tick {k} arrived after tick {self.state.index}: ignored')
            return
        while self.state.index < k:
            self.state = current_advance(self.params, self.state, self.dt)
        self.publish(stamp)

    def realtime_tick(self) -> None:
        self.publish(self.get_clock().now().nanoseconds)
        self.state = current_advance(self.params, self.state, self.dt)

    def publish(self, stamp_ns: int) -> None:
        self.pub.publish(m.current_bytes(current_ned(self.params, self.state), stamp_ns))
        self.diag.update(speed_m_s=self.state.speed_m_s, tick=self.state.index)


def main(args: list[str] | None = None) -> int:
    return run_node(CurrentDisturbance, args)


if __name__ == '__main__':
    raise SystemExit(main())
