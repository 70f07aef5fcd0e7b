"""The node executables, one per module (architecture.md §3).

Importing this package first, in a node executable only, installs a handler that remembers a
SIGINT or SIGTERM that comes while the node is still importing (up to a second on a loaded
machine): before, Ctrl-C then printed a KeyboardInterrupt traceback, SIGTERM killed the node
with 143, and a SIGINT that a shell had set to be ignored was lost. ``run_node`` then exits 0
at once (runtime/node.py ``early_stop_requested``).
"""

import signal
import sys
from pathlib import Path

EARLY_STOP: list[int] = []
EXECUTABLES = ('plant_simulator', 'current_disturbance', 'los_guidance', 'heading_controller',
               'tail_servo_driver', 'hardware_bridge', 'mcap_recorder', 'mcap_replayer')


def _remember(signum: int, _frame: object) -> None:
    EARLY_STOP.append(signum)


if sys.argv and Path(sys.argv[0]).stem in EXECUTABLES:  # not in a command that composes nodes
    for _sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_sig, _remember)
