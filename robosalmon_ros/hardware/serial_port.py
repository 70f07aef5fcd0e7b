"""The one pyserial user: a serial port with a reader thread, a writer thread and reopening.

The reader puts ``(host ns, bytes)`` chunks into a queue that the node drains from a timer; the
writer sends queued packets, so no ROS callback ever blocks on the port. A port that cannot be
opened, or fails while open (the board unplugged, the emulator gone), is closed and reopened
with a back-off from ``reopen_min_s`` doubling to ``reopen_max_s``; ``generation`` counts the
successful opens, so the node can tell a reconnection. Garbage is the parser's business: this
layer only moves bytes.
"""

import contextlib
import os
import queue
import stat
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import serial

from robosalmon_ros.runtime.signals import process_stat

Chunk = tuple[int, bytes]

# in a fake-board's link folder (hardware/fake_board.py): the pid of the emulator that made
# the links
PID_FILE = 'fake-board.pid'


def process_started(pid: int) -> int | None:
    """When process ``pid`` started (clock ticks since boot, /proc/PID/stat), None when there
    is no such process: with the pid, it names one process (a pid is reused, this is not)."""
    fields = process_stat(pid)
    return None if fields is None else int(fields[19])


def emulator_pid_text() -> str:
    """What an emulator writes to its PID_FILE: its pid and start time."""
    return f'{os.getpid()} {process_started(os.getpid())}\n'


def dead_emulator_link(port: str) -> str | None:
    """Why ``port`` must not be opened when it is a link made by an emulator that is gone (its
    folder's PID_FILE names a process that no longer runs: the pid gone, or another process's
    now), else None."""
    link = Path(port)
    pid_file = link.parent / PID_FILE
    if not link.is_symlink() or not pid_file.is_file():
        return None
    try:
        pid_text, started_text = pid_file.read_text().split()
        pid, started = int(pid_text), int(started_text)
    except (OSError, ValueError):
        return f'{port}: {pid_file} is not a fake-board pid file'
    if process_started(pid) != started:
        return (f'{port} is a link left by a fake-board that is gone (pid {pid}, {pid_file}): '
                'its pseudo-terminal may belong to another program now; start fake-board again')
    return None


def missing_ports(**ports: str) -> list[str]:
    """A line for each port (by its option's name: ``pic_port='/dev/ttyUSB1'``) that is not
    there (yet): no such device, or a link to none. Not an error: a board may be plugged in
    later, and the bridge keeps trying."""
    return [f'--{option.replace("_", "-")} {port} does not exist (yet'
            + (f': a link to {os.readlink(port)}, which is gone' if os.path.islink(port) else '')
            + '): the bridge keeps trying' for option, port in ports.items()
            if not os.path.exists(port)]


def ports_problem(*ports: str) -> str | None:
    """What is wrong with the serial ports given (None: usable, or not there yet: a board may
    be plugged in later and the bridge says it is absent meanwhile): empty, one port twice, a
    link left by a fake-board that is gone, or not a serial device."""
    if any(not p.strip() for p in ports):
        return '--pololu-port and --pic-port name the serial ports (an empty one names none)'
    if len(set(ports)) < len(ports):
        return f'--pololu-port and --pic-port are one port ({ports[0]}): the board has two'
    devices = [os.path.realpath(port) for port in ports]
    if len(set(devices)) < len(devices):  # one device under two names (a link and its target)
        return (f'--pololu-port {ports[0]} and --pic-port {ports[1]} are one device '
                f'({devices[0]}): the board has two')
    for port in ports:
        dead = dead_emulator_link(port)
        if dead:
            return dead
        try:
            mode = os.stat(port).st_mode
        except FileNotFoundError:
            continue
        except OSError as exc:
            return f'{port}: {exc.strerror or exc}'
        if not stat.S_ISCHR(mode):
            return f'{port} is not a serial device (a character device, e.g. /dev/ttyUSB0)'
        # a serial port is a terminal (/dev/null, say, is a character device but none)
        try:
            fd = os.open(port, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
        except OSError as exc:
            return f'{port}: cannot open it: {exc.strerror or exc}'
        try:
            if not os.isatty(fd):
                return f'{port} is not a serial device (not a terminal, e.g. /dev/ttyUSB0)'
        finally:
            os.close(fd)
    return None


@dataclass
class PortStatus:
    connected: bool = False
    generation: int = 0
    last_error: str = ''
    bytes_in: int = 0
    bytes_out: int = 0
    write_failures: int = 0
    callback_errors: int = 0


@dataclass
class SerialPort:
    """A named serial device (``/dev/ttyUSB0``, a pseudo-terminal or a symlink to one)."""

    path: str
    baud: int
    read_timeout_s: float = 0.01
    reopen_min_s: float = 0.1
    reopen_max_s: float = 2.0
    clock_ns: Callable[[], int] = time.monotonic_ns
    # called from the reader thread after each chunk (e.g. a ROS guard condition's trigger), so
    # the consumer drains at once instead of on its next poll
    on_data: Callable[[], None] | None = None
    status: PortStatus = field(default_factory=PortStatus)
    _incoming: queue.SimpleQueue[Chunk] = field(default_factory=queue.SimpleQueue)
    _outgoing: queue.SimpleQueue[bytes | None] = field(default_factory=queue.SimpleQueue)
    _port: serial.Serial | None = field(default=None, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False)
    _stop: threading.Event = field(default_factory=threading.Event, init=False)
    _threads: list[threading.Thread] = field(default_factory=list, init=False)

    def start(self) -> None:
        for target, name in ((self._read_loop, 'reader'), (self._write_loop, 'writer')):
            thread = threading.Thread(target=target, name=f'{self.path} {name}', daemon=True)
            thread.start()
            self._threads.append(thread)

    def stop(self) -> None:
        self._stop.set()
        self._outgoing.put(None)
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._close('stopped')

    def send(self, data: bytes) -> bool:
        """Queue bytes for the writer; False when the port is not open (nothing queued)."""
        if not self.status.connected:
            return False
        self._outgoing.put(data)
        return True

    def waiting(self) -> int:
        """Bytes the OS holds that the reader has not taken yet (0 when closed): after a stall
        of this process they tell a slow host from a silent device."""
        with self._lock:
            port = self._port
        if port is None:
            return 0
        try:
            return int(port.in_waiting)
        except (serial.SerialException, OSError, TypeError, AttributeError):
            return 0

    def drain(self) -> list[Chunk]:
        chunks = []
        while True:
            try:
                chunks.append(self._incoming.get_nowait())
            except queue.Empty:
                return chunks

    # ---- threads --------------------------------------------------------------------------------
    def _open(self) -> serial.Serial | None:
        with self._lock:
            if self._port is not None:
                return self._port
        dead = dead_emulator_link(self.path)
        if dead:  # checked at every reopen: its pseudo-terminal may be another program's now
            self.status.last_error = dead
            return None
        try:
            port = serial.Serial(self.path, self.baud, timeout=self.read_timeout_s,
                                 write_timeout=1.0, exclusive=False)
        except (serial.SerialException, OSError, ValueError) as exc:
            self.status.last_error = f'cannot open {self.path}: {exc}'
            return None
        with self._lock:
            self._port = port
            self.status.connected = True
            self.status.generation += 1
            self.status.last_error = ''
        return port

    def _close(self, reason: str) -> None:
        with self._lock:
            port, self._port = self._port, None
            if port is not None:
                self.status.connected = False
                self.status.last_error = reason
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    def _read_loop(self) -> None:
        backoff = self.reopen_min_s
        while not self._stop.is_set():
            port = self._open()
            if port is None:
                self._stop.wait(backoff)
                backoff = min(self.reopen_max_s, backoff * 2.0)
                continue
            backoff = self.reopen_min_s
            try:
                data = port.read(max(1, port.in_waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                # TypeError/AttributeError: pyserial's read on a port closed under it
                self._close(f'{self.path} failed: {exc}')
                continue
            if data:
                self.status.bytes_in += len(data)
                self._incoming.put((self.clock_ns(), bytes(data)))
                if self.on_data is not None:
                    try:
                        self.on_data()
                    except Exception as exc:  # the reader must outlive its consumer's bugs
                        self.status.callback_errors += 1
                        self.status.last_error = f'on_data failed: {exc!r}'

    def _write_loop(self) -> None:
        while not self._stop.is_set():
            data = self._outgoing.get()
            if data is None:
                return
            with self._lock:
                port = self._port
            if port is None:
                self.status.write_failures += 1
                continue
            try:
                port.write(data)
                self.status.bytes_out += len(data)
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                self.status.write_failures += 1
                self._close(f'{self.path} write failed: {exc}')
