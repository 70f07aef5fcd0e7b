"""``robosalmon calibrate-servo``: a slow pulse sweep against the shaft pot, fitted and written
as ``servo_calibration.yaml`` (hardware.md §3).

The servo is switched on and stepped from the middle of ``from_us``..``to_us`` out to each end
(an end stop is reached last, so the position loop's integral, which winds up against a stop,
biases no sample); at each step it dwells
``dwell_s`` and the pot readings of the dwell's second half are averaged. The fit
(core/servo_calibration.py :func:`fit_calibration`) finds the end stops, where the pot stops
following the pulse, and keeps ``margin_us`` inside them. The pot's counts per radian are a
property of the pot, not of the sweep: they come from ``adc_per_rad`` (by default the current
calibration's). The servo goes back to neutral at the end, and limp if the sweep fails.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from robosalmon_ros.board import pololu
from robosalmon_ros.board.pic_telemetry import PotSample, TelemetryParser
from robosalmon_ros.board.servo_calibration import (
    CalibrationError,
    ServoCalibration,
    calibration_to_mapping,
    fit_calibration,
)
from robosalmon_ros.hardware.serial_port import SerialPort

APPROACH_S = 1.5  # time to reach the sweep's first pulse (0.23 s / 60 deg at 4.8 V)
# No pot frame for this long: the telemetry has stopped. A loaded host stalls the board (or its
# emulator) for tenths of a second, longer than a dwell's half; a step then waits for readings.
TELEMETRY_GAP_S = 2.0


@dataclass(frozen=True)
class Sweep:
    from_us: float = 900.0
    to_us: float = 2100.0
    step_us: float = 25.0
    dwell_s: float = 0.2
    margin_us: float = 50.0

    def __post_init__(self) -> None:
        for name in ('from_us', 'to_us'):
            value = getattr(self, name)
            if not 500.0 <= value <= 2500.0:
                raise CalibrationError(f'{name} = {value} outside 500..2500 us')
        if not (self.step_us > 0.0 and self.dwell_s > 0.0 and self.margin_us >= 0.0):
            raise CalibrationError('step_us and dwell_s must be > 0, margin_us >= 0')
        if abs(self.to_us - self.from_us) < 10.0 * self.step_us:
            raise CalibrationError('the sweep needs at least 10 steps')

    def pulses(self) -> list[float]:
        n = round(abs(self.to_us - self.from_us) / self.step_us) + 1
        return [float(v) for v in np.linspace(self.from_us, self.to_us, n)]

    def halves(self) -> tuple[list[float], list[float]]:
        """The sweep as two runs outward from its middle: the servo reaches each end stop
        last, so the loop integral that winds up against a stop never biases a sample."""
        pulses = self.pulses()
        mid = len(pulses) // 2
        return pulses[mid::-1], pulses[mid + 1:]


@dataclass(frozen=True)
class CalibrationRun:
    calibration: ServoCalibration
    pulses_us: tuple[float, ...]
    adc: tuple[float, ...]


def wait_for_telemetry(pic: SerialPort, parser: TelemetryParser, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for _, chunk in pic.drain():
            if any(isinstance(f.payload, PotSample) for f in parser.feed(chunk)):
                return
        time.sleep(0.01)
    raise CalibrationError(f'no pot telemetry on {pic.path} within {timeout_s:.0f} s')


def _dwell(pic: SerialPort, parser: TelemetryParser, dwell_s: float) -> list[int]:
    """The pot readings (counts) of one step's dwell: those received in its second half, or,
    when a stall left that half empty, the first received after it. Empty only when no pot
    frame came for TELEMETRY_GAP_S."""
    start = time.monotonic()
    settle, end = start + dwell_s / 2.0, start + dwell_s
    last_frame = start
    readings: list[int] = []
    pic.drain()
    while True:
        now = time.monotonic()
        if (now >= end and readings) or now - last_frame > TELEMETRY_GAP_S:
            return readings
        for received_ns, chunk in pic.drain():
            for frame in parser.feed(chunk):
                if isinstance(frame.payload, PotSample):
                    last_frame = received_ns * 1e-9
                    if last_frame >= settle:
                        readings.append(frame.payload.adc)
        time.sleep(0.005)


def run_calibration(pololu_port: str, pic_port: str, adc_per_rad: float, channel: int = 0,
                    pololu_baud: int = 9600, pic_baud: int = 115200,
                    sweep: Sweep = Sweep(),
                    progress: Callable[[float, float], None] | None = None) -> CalibrationRun:
    """Sweep and fit; raises CalibrationError (no telemetry, a servo that does not move)."""
    board = SerialPort(pololu_port, pololu_baud)
    pic = SerialPort(pic_port, pic_baud)
    parser = TelemetryParser()
    board.start()
    pic.start()
    pulses: list[float] = []
    means: list[float] = []
    try:
        wait_for_telemetry(pic, parser, 10.0)
        deadline = time.monotonic() + 10.0
        while not board.send(pololu.set_parameters(channel, on=True)):
            if time.monotonic() > deadline:
                raise CalibrationError(f'cannot open the Pololu port {pololu_port}')
            time.sleep(0.05)
        steps: list[float | None] = []
        for half in sweep.halves():
            steps += [None, *half]  # None: go to the half's first pulse and settle
        for index, pulse in enumerate(steps):
            if pulse is None:
                first = steps[index + 1]
                assert first is not None
                board.send(pololu.set_position_absolute(
                    channel, pololu.pulse_us_to_half_us(first)))
                time.sleep(APPROACH_S)
                continue
            board.send(pololu.set_position_absolute(channel, pololu.pulse_us_to_half_us(pulse)))
            readings = _dwell(pic, parser, sweep.dwell_s)
            if not readings:
                raise CalibrationError(
                    f'telemetry stopped during the sweep (at {pulse:.0f} us): no pot frame '
                    f'in {TELEMETRY_GAP_S:.0f} s')
            pulses.append(pulse)
            means.append(float(np.mean(readings)))
            if progress is not None:
                progress(pulse, means[-1])
        calibration = fit_calibration(pulses, means, 1.0 / adc_per_rad, sweep.margin_us)
        board.send(pololu.set_position_absolute(
            channel, pololu.pulse_us_to_half_us(calibration.neutral_us)))
        time.sleep(0.1)
    except BaseException:
        # whatever stopped the sweep (no telemetry, Ctrl-C), it may have left the servo pushing
        # against an end stop: let it go limp
        board.send(pololu.set_parameters(channel, on=False))
        time.sleep(0.1)
        raise
    finally:
        board.stop()
        pic.stop()
    return CalibrationRun(calibration, tuple(pulses), tuple(means))


def write_calibration(path: Path, run: CalibrationRun, ports: str) -> None:
    doc = calibration_to_mapping(run.calibration)
    header = (f'# Servo calibration written by robosalmon calibrate-servo on '
              f'{time.strftime("%Y-%m-%d %H:%M:%S")} from a sweep of {len(run.pulses_us)} '
              f'steps ({ports}).\n# sweep: pulse_us -> mean pot counts\n')
    header += ''.join(f'#   {p:7.1f} {a:8.2f}\n' for p, a in zip(
        run.pulses_us, run.adc, strict=True))
    path.write_text(header + yaml.safe_dump(doc, sort_keys=False))
