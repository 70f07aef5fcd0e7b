"""The board emulator behind ``robosalmon fake-board``: the Pololu servo controller and the PIC on
two pseudo-terminals.

The Pololu side decodes what the bridge writes (core/pololu.py) and drives a simulated
HS-5645MG (core/servo.py :func:`servo_step`, with end stops); the PIC side streams RSP/1
telemetry (core/pic_telemetry.py): POT_SAMPLE at ``telemetry_hz`` from a simulated pot, HELLO
once a second, HEADING when ``heading`` is on. Its mapping from pulse to angle to ADC counts is
its own (:class:`BoardModel`), so ``robosalmon calibrate-servo`` has something to find.

With ``link_dir`` the two ports are also symlinks ``DIR/pololu`` and ``DIR/pic``, replaced
atomically at each start, so an emulator stopped and started again comes back at the same paths
(as a board unplugged and plugged in again does for the bridge; stopped, the links go as its
ports do). ``DIR/fake-board.pid`` beside
them holds the emulator's pid: a link left by an emulator that was killed points at a freed
pseudo-terminal that another program may own by then (``serial_port.dead_emulator_link`` tells
it). :meth:`FakeBoard.close` (``fake-board`` on SIGINT or SIGTERM) removes links and pid file.
"""

import contextlib
import math
import os
import random
import select
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from robosalmon_ros.board import pic_telemetry as pic
from robosalmon_ros.board import pololu
from robosalmon_ros.core.servo import ServoParams, ServoState, servo_step
from robosalmon_ros.hardware.serial_port import PID_FILE, emulator_pid_text

STEP_S = 0.001  # emulator loop
SERVO_SUBSTEP_S = 0.0005  # the simulated servo's integration step
# a loop later than this (an emulator stopped with SIGSTOP) catches up this much servo time
MAX_CATCH_UP_S = 5.0


@dataclass(frozen=True)
class BoardModel:
    """The emulated hardware's truth. Pulse to servo angle: (pulse - neutral_us) / us_per_rad;
    pot: adc = adc_at_neutral + adc_per_rad * angle (+ noise, rounded, 0..1023). End stops at
    ``stop_low_rad`` and ``stop_high_rad``. HEADING frames (when on) carry ``yaw_deg`` turning
    at ``yaw_rate_deg_s``."""

    neutral_us: float = 1510.0
    us_per_rad: float = 560.0
    adc_at_neutral: float = 505.0
    adc_per_rad: float = 217.0  # the pot: 1023 counts over 270 deg
    adc_noise: float = 0.3
    # symmetric about the zero angle: the calibration takes the centre of travel for zero
    stop_low_rad: float = math.radians(-55.0)
    stop_high_rad: float = math.radians(55.0)
    telemetry_hz: float = 100.0
    heading: bool = False
    yaw_deg: float = 30.0
    yaw_rate_deg_s: float = 0.0
    servo_channel: int = 0  # the board output the tail servo is plugged into
    seed: int = 1

    def angle_of_pulse_rad(self, pulse_us: float) -> float:
        return (pulse_us - self.neutral_us) / self.us_per_rad

    def adc_of_angle(self, angle_rad: float, noise: float) -> int:
        value = round(self.adc_at_neutral + self.adc_per_rad * angle_rad + noise)
        return min(pic.ADC_MAX, max(0, value))


LOG_LENGTH = 100_000  # about half an hour of commands at 50 Hz


@dataclass
class BoardLog:
    """What the emulator saw and sent, with host times (monotonic s): the decoded Pololu
    commands and the POT_SAMPLE frames' write times (the newest LOG_LENGTH of each)."""

    commands: deque[tuple[float, pololu.PololuCommand]] = field(
        default_factory=lambda: deque(maxlen=LOG_LENGTH))
    frame_times: deque[float] = field(default_factory=lambda: deque(maxlen=LOG_LENGTH))
    frames_sent: int = 0


def _open_pty() -> tuple[int, int, str]:
    """(master fd, slave fd, slave path) of a raw pseudo-terminal."""
    master, slave = os.openpty()
    # raw before anything is written: no echo, no CR/LF translation of binary data
    tty.setraw(master)
    tty.setraw(slave)
    # a full line (nobody reading) must not block the emulator
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


def _link(link: Path, target: str) -> None:
    tmp = link.with_name(link.name + '.tmp')
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(target)
    os.replace(tmp, link)


@dataclass
class FakeBoard:
    """Start with :meth:`start`, stop with :meth:`stop` (the ports vanish, as an unplugged
    board's do); :meth:`start` again comes back (at the same symlinks)."""

    model: BoardModel = field(default_factory=BoardModel)
    link_dir: Path | None = None
    servo: ServoParams = field(default_factory=ServoParams)
    log: BoardLog = field(default_factory=BoardLog)
    # the host's clock (monotonic seconds): the servo moves, and the PIC counts, on it
    clock: Callable[[], float] = time.monotonic
    pololu_path: str = ''
    pic_path: str = ''
    _fds: list[int] = field(default_factory=list, init=False)
    _thread: threading.Thread | None = field(default=None, init=False)
    _stop: threading.Event = field(default_factory=threading.Event, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False)
    _state: ServoState = field(default_factory=ServoState, init=False)
    _target_rad: float | None = field(default=None, init=False)  # None: limp / not yet on
    _on: bool = field(default=False, init=False)
    _garbage: bytearray = field(default_factory=bytearray, init=False)
    _silent: bool = field(default=False, init=False)
    _start_s: float = field(default=0.0, init=False)  # monotonic time of the PIC clock's 0

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self.running:
            return
        pololu_master, pololu_slave, self.pololu_path = _open_pty()
        pic_master, pic_slave, self.pic_path = _open_pty()
        # the emulator keeps the slave ends open too, so the ports exist until stop()
        self._fds = [pololu_master, pic_master, pololu_slave, pic_slave]
        if self.link_dir is not None:
            self.link_dir.mkdir(parents=True, exist_ok=True)
            _link(self.link_dir / 'pololu', self.pololu_path)
            _link(self.link_dir / 'pic', self.pic_path)
            tmp = self.link_dir / f'{PID_FILE}.tmp'
            tmp.write_text(emulator_pid_text())
            os.replace(tmp, self.link_dir / PID_FILE)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, args=(pololu_master, pic_master),
                                        name='fake board', daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """The ports vanish, links included, as an unplugged board's device nodes do: a
        bridge that keeps reopening a link must not find the pseudo-terminal the kernel hands
        to the next program that asks."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread = None
        if self.link_dir is not None:
            for name, target in (('pololu', self.pololu_path), ('pic', self.pic_path)):
                link = self.link_dir / name
                with contextlib.suppress(OSError):
                    if os.readlink(link) == target:  # (a later emulator's is left alone)
                        link.unlink()
        for fd in self._fds:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._fds = []

    def close(self) -> None:
        """:meth:`stop` (the links go), then the pid file (if still this emulator's)."""
        self.stop()
        if self.link_dir is None:
            return
        pid_file = self.link_dir / PID_FILE
        with contextlib.suppress(OSError):
            if pid_file.read_text() == emulator_pid_text():
                pid_file.unlink()

    # ---- what tests and the calibration read ---------------------------------------------------
    @property
    def servo_angle_rad(self) -> float:
        with self._lock:
            return self._state.angle_rad

    @property
    def servo_on(self) -> bool:
        with self._lock:
            return self._on

    def silence(self, silent: bool) -> None:
        """Stop (or resume) the telemetry while the ports stay open: a PIC that hangs."""
        with self._lock:
            self._silent = silent

    def pic_time_us(self) -> int:
        """The emulated PIC's clock now (us, u32), for frames a test injects."""
        with self._lock:
            start = self._start_s
        return int((self.clock() - start) * 1e6) & 0xFFFFFFFF

    def inject(self, data: bytes) -> None:
        """Bytes to put on the PIC line before the next frame (garbage, a broken frame)."""
        with self._lock:
            self._garbage += data

    # ---- the emulator loop ----------------------------------------------------------------------
    def _run(self, pololu_fd: int, pic_fd: int) -> None:
        decoder = pololu.PololuDecoder()
        rng = random.Random(self.model.seed)
        period = 1.0 / self.model.telemetry_hz
        start = self.clock()
        with self._lock:
            self._start_s = start
        next_frame = start
        next_hello = start
        seq = 0
        heading_seq = 0
        last = start
        while not self._stop.is_set():
            readable, _, _ = select.select([pololu_fd], [], [], STEP_S)
            now = self.clock()
            with self._lock:
                # the servo moves on the host's clock, however late this loop runs (a loaded
                # machine): all the time since the last step, in sub-steps no longer than a
                # loop's, under the command it had (what arrives now acts from now)
                elapsed = min(MAX_CATCH_UP_S, now - last)
                self._state = servo_step(
                    self.servo, self._state, self._target_rad if self._on else None,
                    elapsed, n_sub=max(2, math.ceil(elapsed / SERVO_SUBSTEP_S)),
                    stops_rad=(self.model.stop_low_rad, self.model.stop_high_rad))
                angle = self._state.angle_rad
                garbage, self._garbage = bytes(self._garbage), bytearray()
                silent = self._silent
            last = now
            if readable:
                try:
                    data = os.read(pololu_fd, 256)
                except OSError:
                    data = b''
                for command in decoder.feed(data):
                    self._apply(command, now)
            out = garbage
            sent_frame = False
            t_us = int((now - start) * 1e6) & 0xFFFFFFFF
            if now >= next_hello:
                # the first HELLO after a start says so (the host restarts its clock then)
                flags = pic.HELLO_FLAG_BOOT if now == start or next_hello == start else 0
                out += pic.encode_hello(1, round(self.model.telemetry_hz), 5000, flags)
                next_hello += 1.0
            if now >= next_frame:
                adc = self.model.adc_of_angle(angle, rng.gauss(0.0, self.model.adc_noise))
                out += pic.encode_pot_sample(seq, t_us, adc)
                seq = (seq + 1) % 256
                if self.model.heading:
                    yaw = self.model.yaw_deg + self.model.yaw_rate_deg_s * (now - start)
                    yaw = (yaw + 180.0) % 360.0 - 180.0
                    out += pic.encode_heading(heading_seq, t_us, round(yaw * 100),
                                              round(self.model.yaw_rate_deg_s * 100))
                    heading_seq = (heading_seq + 1) % 256
                self.log.frames_sent += 1
                sent_frame = True
                next_frame += period
                if next_frame < now:  # fell behind (a loaded machine): skip, do not burst
                    next_frame = now + period
            if out and not silent:
                with contextlib.suppress(OSError):  # nobody reading: the line's buffer is full
                    os.write(pic_fd, out)
                    if sent_frame:
                        self.log.frame_times.append(self.clock())

    def _apply(self, command: pololu.PololuCommand, now: float) -> None:
        self.log.commands.append((now, command))
        if command.servo != self.model.servo_channel:
            return  # logged, but for another output of the board
        with self._lock:
            if command.on is not None:
                self._on = command.on
            if command.command == 4 and command.half_us is not None:
                self._target_rad = self.model.angle_of_pulse_rad(command.half_us / 2.0)
