"""How a process ends on SIGINT and SIGTERM: nodes and commands alike (no rclpy here, so that
``robosalmon sim`` can use it without loading ROS, and a node executable before anything else).

The exit-code rule (README "Exit codes"): a node, ``record`` and ``replay`` exit 0 on either
signal (that is how they end); a command that produces a run (``sim``, ``mission``) writes what
it has and exits 128 + the signal's number: 130 on SIGINT, 143 on SIGTERM.
"""

import signal
from collections.abc import Callable
from pathlib import Path

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
# the supervising command's PID, for a node to watch (runtime/supervisor.py sets it for every
# node it starts; robosalmon_ros/nodes/__init__.py reads it before any heavy import)
PARENT_PID_ENV = 'ROBOSALMON_PARENT_PID'
# the stop signals that came while a node executable was still importing: remembered by the
# handler robosalmon_ros/nodes/__init__.py installs first, so that run_node exits at once
EARLY_STOP: list[int] = []


def remember_early_stop(signum: int, _frame: object) -> None:
    """The handler of a node executable while it imports: the signal is kept for run_node."""
    EARLY_STOP.append(signum)


def early_stop_requested() -> bool:
    """True when SIGINT or SIGTERM came while the node executable was still importing."""
    return bool(EARLY_STOP)


class StopFlag:
    """Set by SIGINT/SIGTERM; the spin loop checks it between slices (our own handlers, so a
    signal never lands inside the C++ executor). ``on_stop`` runs in the handler: spin_nodes
    ends the slice there, so a lock-step node stops within one callback of the signal.
    ``signum`` is the first stop signal that came (None: none came, or the stop was asked for
    by the program itself)."""

    def __init__(self) -> None:
        self.stop = False
        self.signum: int | None = None
        self.on_stop: Callable[[], object] | None = None

    def install(self) -> None:
        for sig in STOP_SIGNALS:
            signal.signal(sig, self.handle)

    def handle(self, signum: int, _frame: object) -> None:
        self.stop = True
        if self.signum is None:
            self.signum = signum
        if self.on_stop is not None:
            self.on_stop()

    @property
    def exit_code(self) -> int | None:
        """128 + the signal's number for a command ended by a signal (None: no signal)."""
        return None if self.signum is None else 128 + self.signum

    @property
    def signal_name(self) -> str:
        return '' if self.signum is None else signal.Signals(self.signum).name


def process_stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command's name (the first is the state: R, S,
    T for stopped, Z; the 20th the start time in clock ticks since boot), or None when there
    is no such process."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rpartition(')')[2].split()
    except OSError:
        return None


def _signal_mask(pid: int, field: str) -> int:
    """A signal mask of /proc/PID/status (``SigIgn``, ``SigCgt``); 0 when there is no such
    process."""
    try:
        text = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return 0
    for line in text.splitlines():
        if line.startswith(f'{field}:'):
            return int(line.split()[1], 16)
    return 0


def signal_ignored(pid: int, signum: int) -> bool:
    """Whether process ``pid`` ignores ``signum`` now (SigIgn of /proc/PID/status; False when
    there is no such process). A child of a parent that ignores SIGINT (a shell's background
    job, a pytest-xdist worker started by one) ignores it too until its Python sets a handler:
    a SIGINT sent in that window is lost."""
    return bool(_signal_mask(pid, 'SigIgn') >> (signum - 1) & 1)


def signal_caught(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` now (SigCgt of /proc/PID/status).
    A node executable's Python catches SIGTERM once robosalmon_ros/nodes/__init__.py ran (the
    interpreter sets none of its own): until then a SIGINT ends it with a KeyboardInterrupt."""
    return bool(_signal_mask(pid, 'SigCgt') >> (signum - 1) & 1)
