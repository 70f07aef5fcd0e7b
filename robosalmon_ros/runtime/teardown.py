"""A watchdog for rclpy's part of a node's teardown, which can hang holding the GIL.

Fast DDS's destruction of a node very rarely never returns after SIGINT (the main thread stuck
in rclpy's ``destroy_when_not_in_use``, a C++ call that keeps the GIL), so no Python thread can
act. Two timers that run no Python do: faulthandler's thread writes every thread's stack to
stderr under a ``Timeout`` header, and half a second later a POSIX timer's thread calls
``_exit`` with the node's own exit code. Without ``timer_create`` (not Linux/glibc),
faulthandler exits the process itself, with code 1.
"""

import ctypes
import faulthandler
import sys
from typing import Any

# wall seconds rclpy's part of a node's teardown may take (node and context destruction; well
# under a second normally)
TEARDOWN_TIMEOUT_S = 5.0
# after faulthandler's dump, so the stacks are written before the process ends
EXIT_AFTER_DUMP_S = 0.5
CLOCK_MONOTONIC = 1
SIGEV_THREAD = 2


class _TimeSpec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [('it_interval', _TimeSpec), ('it_value', _TimeSpec)]


class _SigEvent(ctypes.Structure):
    """glibc's struct sigevent (64 bytes) for SIGEV_THREAD."""

    _fields_ = [
        ('sigev_value', ctypes.c_void_p),  # union sigval: the int handed to the function
        ('sigev_signo', ctypes.c_int),
        ('sigev_notify', ctypes.c_int),
        ('sigev_notify_function', ctypes.c_void_p),
        ('sigev_notify_attributes', ctypes.c_void_p),
        ('_pad', ctypes.c_byte * 32),
    ]


def _libc() -> Any:
    """libc with timer_create and _exit, or None where it has none (not Linux/glibc)."""
    if not sys.platform.startswith('linux'):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.timer_create  # noqa: B018 - raises AttributeError when missing
    except (OSError, AttributeError):
        return None
    return libc


class TeardownWatchdog:
    """Armed around rclpy's part of the teardown; ends the process if it outlasts
    ``timeout_s`` (seconds, wall clock)."""

    def __init__(self, timeout_s: float | None = None) -> None:
        self.timeout_s = TEARDOWN_TIMEOUT_S if timeout_s is None else timeout_s
        self.libc = _libc()
        self.timer: ctypes.c_void_p | None = None

    def arm(self, exit_code: int) -> None:
        """From now on, a hang of ``timeout_s`` dumps the stacks and exits with ``exit_code``."""
        faulthandler.dump_traceback_later(self.timeout_s, file=sys.stderr,
                                          exit=self.libc is None)
        if self.libc is None:
            return
        # the timer's thread calls _exit(sigev_value): union sigval travels in the first
        # integer argument register, where _exit reads its int
        event = _SigEvent(sigev_value=exit_code, sigev_notify=SIGEV_THREAD,
                          sigev_notify_function=ctypes.cast(self.libc._exit, ctypes.c_void_p))
        timer = ctypes.c_void_p()
        if self.libc.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)):
            faulthandler.dump_traceback_later(self.timeout_s, file=sys.stderr, exit=True)
            return
        self.timer = timer
        after_s = self.timeout_s + EXIT_AFTER_DUMP_S
        spec = _ITimerSpec(it_value=_TimeSpec(int(after_s), int(after_s % 1.0 * 1e9)))
        self.libc.timer_settime(timer, 0, ctypes.byref(spec), None)

    def disarm(self) -> None:
        faulthandler.cancel_dump_traceback_later()
        if self.timer is not None:
            self.libc.timer_delete(self.timer)
            self.timer = None
