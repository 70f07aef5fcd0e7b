"""The board emulator itself (issue 25): its servo moves on the host's clock however late its
loop runs, so that what it measures is the servo's physics and not the machine's load (a HIL
bag's servo fit missed by 2 deg when three graphs shared two cores)."""

import os
import threading
import time

from robosalmon_ros.board import pololu
from robosalmon_ros.core.servo import ServoParams, ServoState, servo_step
from robosalmon_ros.hardware.fake_board import SERVO_SUBSTEP_S, BoardModel, FakeBoard

TARGET_RAD = 0.8


class StoppedClock:
    """A host clock that moves only when the test says so."""

    def __init__(self) -> None:
        self.now_s = 100.0
        self.lock = threading.Lock()

    def __call__(self) -> float:
        with self.lock:
            return self.now_s

    def advance(self, seconds: float) -> None:
        with self.lock:
            self.now_s += seconds


def wait_for(predicate: object, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():  # type: ignore[operator]
        assert time.monotonic() < deadline, 'the emulator loop did not run'
        time.sleep(0.002)


def test_a_late_loop_moves_the_servo_by_all_the_time_that_passed() -> None:
    clock = StoppedClock()
    model = BoardModel()
    board = FakeBoard(model, clock=clock)
    board.start()
    try:
        fd = os.open(board.pololu_path, os.O_WRONLY | os.O_NOCTTY)
        try:
            half_us = round(2 * (model.neutral_us + model.us_per_rad * TARGET_RAD))
            os.write(fd, pololu.set_parameters(model.servo_channel, True)
                     + pololu.set_position_absolute(model.servo_channel, half_us))
        finally:
            os.close(fd)
        wait_for(lambda: len(board.log.commands) >= 2)
        time.sleep(0.05)  # many loops on a clock that stands still: nothing moves
        assert board.servo_angle_rad == 0.0
        clock.advance(0.08)  # one loop 80 ms late, as on a loaded machine
        wait_for(lambda: board.servo_angle_rad != 0.0)
        expected = servo_step(ServoParams(), ServoState(), TARGET_RAD, 0.08,
                              n_sub=round(0.08 / SERVO_SUBSTEP_S),
                              stops_rad=(model.stop_low_rad, model.stop_high_rad))
        # (the loop capped a late step at 20 ms: 0.05 rad where the servo was at 0.37)
        assert abs(board.servo_angle_rad - expected.angle_rad) < 1e-4
        assert 0.3 < expected.angle_rad < 0.45
    finally:
        board.stop()


def test_a_port_never_reopens_a_link_its_emulator_left(tmp_path: object) -> None:
    """A bridge reopening a link of an emulator that was killed wrote 4,217 bytes of servo
    commands into the pseudo-terminal another program had been given since: the check is made
    at every open, and an emulator whose pid now belongs to another process is gone too. A
    stopped emulator takes its links with it; started again, they are back."""
    from pathlib import Path

    from robosalmon_ros.hardware.serial_port import PID_FILE, SerialPort, process_started

    links = Path(str(tmp_path)) / 'board'
    board = FakeBoard(BoardModel(), links)
    board.start()
    try:
        assert (links / 'pic').is_symlink() and (links / PID_FILE).is_file()
        pid = os.getpid()
        started = process_started(pid)
        for text in (f'{pid} {started + 1}\n', '4194303 1\n'):  # reused pid; no such pid
            (links / PID_FILE).write_text(text)
            port = SerialPort(str(links / 'pic'), 115200)
            port.start()
            try:
                wait_for(lambda port=port: port.status.last_error)
                assert not port.status.connected
                assert 'a link left by a fake-board that is gone' in port.status.last_error
            finally:
                port.stop()
        (links / PID_FILE).write_text(f'{pid} {started}\n')
        port = SerialPort(str(links / 'pic'), 115200)
        port.start()
        try:
            wait_for(lambda: port.status.connected)
        finally:
            port.stop()
        board.stop()
        assert not (links / 'pic').exists() and not (links / 'pic').is_symlink()
        board.start()
        assert (links / 'pic').is_symlink()
    finally:
        board.close()
    assert sorted(links.iterdir()) == []
