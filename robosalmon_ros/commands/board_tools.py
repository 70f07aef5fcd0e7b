"""``robosalmon fake-board`` and ``calibrate-servo``: the board emulator and the servo
calibration sweep."""

import argparse
import sys
from pathlib import Path

from robosalmon_ros.commands.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
)


def cmd_fake_board(args: argparse.Namespace) -> int:
    """robosalmon fake-board [--link-dir DIR]: the board emulator on two pseudo-terminals."""
    import time

    from robosalmon_ros.hardware.fake_board import BoardModel, FakeBoard
    from robosalmon_ros.runtime.signals import StopFlag

    model = BoardModel(telemetry_hz=args.telemetry_hz, heading=args.heading,
                       yaw_deg=args.yaw_deg, yaw_rate_deg_s=args.yaw_rate_deg_s)
    board = FakeBoard(model, Path(args.link_dir) if args.link_dir else None)
    # the handlers before the ports are announced: a SIGINT right after them is a clean stop.
    # A flag, not a threading.Event: the handler runs between two bytecodes of the main thread,
    # which may then hold the Event's own lock (its wait waking from a time-out, as after a
    # SIGSTOP): set() there waited on that lock for ever
    stop = StopFlag()
    stop.install()
    board.start()
    link = Path(args.link_dir) if args.link_dir else None
    print(f'pololu: {link / "pololu" if link else board.pololu_path}')
    print(f'pic: {link / "pic" if link else board.pic_path}', flush=True)
    # a timed sleep: a signal the kernel hands to the emulator's thread (it may, e.g. on the
    # SIGINT right after a SIGCONT) runs its handler only once the main thread wakes
    while not stop.stop:
        time.sleep(0.2)
    board.close()  # no link left pointing at a freed pseudo-terminal
    print(f'fake-board: {len(board.log.commands)} Pololu commands, '
          f'{board.log.frames_sent} telemetry frames', file=sys.stderr)
    return EXIT_OK


def cmd_calibrate_servo(args: argparse.Namespace) -> int:
    """robosalmon calibrate-servo --pololu-port P --pic-port Q [--out FILE]."""
    from robosalmon_ros.board.servo_calibration import CalibrationError
    from robosalmon_ros.hardware.calibrate import Sweep, run_calibration, write_calibration
    from robosalmon_ros.hardware.serial_port import ports_problem
    from robosalmon_ros.interface.config import config_dir, load_calibration

    try:
        adc_per_rad = args.adc_per_rad or load_calibration().adc_per_rad
        sweep = Sweep(args.from_us, args.to_us, args.step_us, args.dwell_s, args.margin_us)
        out = Path(args.out) if args.out else config_dir() / 'servo_calibration.yaml'
    except (CalibrationError, FileNotFoundError) as exc:  # (no config folder found)
        print(f'robosalmon calibrate-servo: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    problem = ports_problem(args.pololu_port, args.pic_port)
    if problem:
        print(f'robosalmon calibrate-servo: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if not out.parent.is_dir():  # said before the sweep, not after it
        print(f'robosalmon calibrate-servo: --out {out}: no folder {out.parent}',
              file=sys.stderr)
        return EXIT_BAD_INPUT

    def progress(pulse: float, adc: float) -> None:
        print(f'  {pulse:7.1f} us -> {adc:7.1f} counts', file=sys.stderr)

    try:
        run = run_calibration(args.pololu_port, args.pic_port, adc_per_rad, args.servo_channel,
                              args.pololu_baud, args.pic_baud, sweep, progress)
    except CalibrationError as exc:
        print(f'robosalmon calibrate-servo: {exc}', file=sys.stderr)
        return EXIT_FAILED
    try:
        write_calibration(out, run, f'{args.pololu_port}, {args.pic_port}')
    except (OSError, UnicodeError) as exc:  # (a path or port name that is not text)
        print(f'robosalmon calibrate-servo: cannot write {out!r}: {exc}', file=sys.stderr)
        return EXIT_FAILED
    cal = run.calibration
    print(f'neutral {cal.neutral_us:.1f} us, {cal.us_per_rad:.1f} us/rad, limits '
          f'{cal.min_us:.0f}..{cal.max_us:.0f} us, pot {cal.adc_at_neutral:.1f} counts at '
          f'neutral, {cal.adc_per_rad:.1f} counts/rad')
    # (a path given in bytes that are not UTF-8 is printed escaped, not a traceback)
    print(f'wrote {out}'.encode(errors='backslashreplace').decode())
    return EXIT_OK
