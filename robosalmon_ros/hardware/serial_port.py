"""The one pyserial user: a serial port with a reader thread, a writer thread and reopening.

The reader puts ``(host ns, bytes)`` chunks into a queue that the node drains from a timer; the
writer sends queued packets, so no ROS callback ever blocks on the port. A port that cannot be
opened, or fails while open (the board unplugged, the emulator gone), is closed and reopened
with a back-off from ``reopen_min_s`` doubling to ``reopen_max_s``; ``generation`` counts the
successful opens, so the node can tell a reconnection. Garbage is the parser's business: this
layer only moves bytes.
"""

import contextlib
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

Chunk = tuple[int, bytes]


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
