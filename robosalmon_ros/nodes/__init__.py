"""The node executables, one per module (architecture.md §3).

Importing this package first, in a node executable only, installs a handler that remembers a
SIGINT or SIGTERM that comes while the node is still importing (up to a second on a loaded
machine): before, Ctrl-C then printed a KeyboardInterrupt traceback, SIGTERM killed the node
with 143, and a SIGINT that a shell had set to be ignored was lost. ``run_node`` then exits 0
at once (runtime/signals.py ``early_stop_requested``).

A node started by a command (runtime/supervisor.py) also asks the kernel for SIGTERM when that
command dies (PR_SET_PDEATHSIG), so that a command killed with SIGKILL leaves no node running.
"""

import os
import signal
import sys
from pathlib import Path

# no rclpy and nothing heavy there: the handler is in place within milliseconds
from robosalmon_ros.runtime.signals import PARENT_PID_ENV, STOP_SIGNALS, remember_early_stop

EXECUTABLES = ('plant_simulator', 'current_disturbance', 'los_guidance', 'heading_controller',
               'tail_servo_driver', 'hardware_bridge', 'mcap_recorder', 'mcap_replayer',
               'foxglove_bridge', 'world_clock')

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _watch_parent() -> None:
    """SIGTERM to this process when the supervising command dies (Linux)."""
    parent = os.environ.pop(PARENT_PID_ENV, '')
    if parent.isdigit():
        watch_parent(int(parent))


def watch_parent(parent: int) -> None:
    """SIGTERM to this process when process ``parent``, its parent, dies (Linux)."""
    if not sys.platform.startswith('linux'):
        return
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:  # it died before the prctl: nothing will tell us
        os.kill(os.getpid(), signal.SIGTERM)


def _started_as_node() -> bool:
    """Whether this process is a node executable (not a command that composes nodes): its
    script, or ``python -m robosalmon_ros.nodes.<name>`` (argv[0] is '-m' while it imports)."""
    if sys.argv and Path(sys.argv[0]).stem in EXECUTABLES:
        return True
    argv = getattr(sys, 'orig_argv', [])
    if '-m' in argv[:-1]:
        module = argv[argv.index('-m') + 1]
        return module.rpartition('.')[0] == __name__ and module.rpartition('.')[2] in EXECUTABLES
    return False


def remember_stop_signals() -> None:
    """SIGINT and SIGTERM kept for run_node from now on (runtime/signals.py
    ``remember_early_stop``): a node executable's first step, forked or not."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, remember_early_stop)


if _started_as_node():
    remember_stop_signals()
    _watch_parent()
