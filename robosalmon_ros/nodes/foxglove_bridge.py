"""foxglove_bridge: the live view, a Foxglove WebSocket server on the graph (live/bridge.py).

Connect Foxglove (or Lichtblick, or any client of ``foxglove.sdk.v1``) to
``ws://<host>:<port>``; open config/foxglove/robosalmon.json as the layout. Not part of the
lock-step: a viewer only reads, at most ``max_rate_hz`` a channel (wall time), best effort. A
web page not in ``allowed_origins``, or a Host header not naming the server, is refused
(live/front.py).
"""

from typing import Any

from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.interface.schema import absolute_namespace
from robosalmon_ros.live.bridge import LiveBridge
from robosalmon_ros.live.front import origin_problem
from robosalmon_ros.runtime.diagnostics import Diagnostics
from robosalmon_ros.runtime.lifecycle import ClosingNode, run_node
from robosalmon_ros.runtime.parameters import ParamTable, StartupError


class FoxgloveBridge(ClosingNode):
    """The Foxglove server of the namespaces shown."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('foxglove_bridge', **kwargs)
        self.bridge: LiveBridge | None = None
        self.table = ParamTable(self, 'foxglove_bridge')
        p = self.table.values()
        try:
            namespaces = tuple(absolute_namespace('namespaces', ns) for ns in p['namespaces'])
        except RoboSalmonError as exc:
            raise StartupError(str(exc)) from None
        namespaces = namespaces or (self.get_namespace(),)
        bad_origin = next(filter(None, map(origin_problem, p['allowed_origins'])), None)
        if bad_origin:
            raise StartupError(f'allowed_origins: {bad_origin}')
        self.diag = Diagnostics(self, hardware_id='robosalmon_live_view')
        logger = self.get_logger()
        try:
            self.bridge = LiveBridge(
                self, p['host'], p['port'], namespaces, p['max_rate_hz'],
                p['discovery_period_s'], p['acceptance_radius_m'], self.say, self.warn,
                p['allowed_origins'])
        except RuntimeError as exc:  # the SDK's: the port taken, an address not ours
            raise StartupError(f'cannot serve on {p["host"]}:{p["port"]}: {exc}') from None
        host = f'[{p["host"]}]' if ':' in p['host'] else p['host']  # an IPv6 address
        logger.info(f'Foxglove live view on ws://{host}:{self.bridge.port} '
                    f'({", ".join(namespaces)})')
        self.diag.set(0, f'serving ws://{host}:{self.bridge.port}', port=self.bridge.port)
        self.create_timer(1.0, self.report)

    def say(self, message: str) -> None:
        self.get_logger().info(message)

    def warn(self, message: str) -> None:
        self.diag.ignored(message)  # logged, and a passing WARN on /diagnostics

    def report(self) -> None:
        if self.bridge is not None:
            self.diag.update(channels=len(self.bridge.forwarded), refused=self.bridge.refused)

    def release(self) -> None:
        if self.bridge is not None:
            self.bridge.stop()


def main(args: list[str] | None = None) -> int:
    return run_node(FoxgloveBridge, args)


if __name__ == '__main__':
    raise SystemExit(main())
