"""A recorded run as the fit reads it: the signals on the tick grid, from any bag of the project.

The topics are found through the registry (bag/report.py's roles), in the namespace given or
the one the bag holds: the pose and body velocity from ``odom`` (or at least the heading and
yaw rate from ``imu/data``), the servo arm angle from ``tail/state`` (simulator, HIL) or
``tail/servo_measured`` (vehicle, HIL), the setpoint from ``tail/servo_setpoint`` and the current
from ``env/current`` (none recorded: still water). What the bag's damage left unreadable is named
in :attr:`Recording.problems`; the rest is used.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from robosalmon_ros.bag.reader import open_bag
from robosalmon_ros.bag.report import (
    ROLES,
    load_run,
    pick_topic,
    vehicle_scope,
)
from robosalmon_ros.bag.writer import BagError
from robosalmon_ros.core.angles import ssa_array
from robosalmon_ros.core.errors import RoboSalmonError
from robosalmon_ros.core.runner import COLUMN
from robosalmon_ros.interface import topics

Array = NDArray[np.float64]

# the columns a replay starts from (the kernel's state order) and compares with
STATE_COLUMNS = ('north_m', 'east_m', 'down_m', 'roll_rad', 'pitch_rad', 'yaw_rad', 'u_m_s',
                 'v_m_s', 'w_m_s', 'p_rad_s', 'q_rad_s', 'r_rad_s')
CURRENT_COLUMNS = ('current_north_m_s', 'current_east_m_s', 'current_down_m_s')
# beyond these a recorded value is no measurement of this vehicle (a glitch, a damaged message):
# it is set aside as missing
PLAUSIBLE = {
    'north_m': 1e6, 'east_m': 1e6, 'down_m': 1e4, 'roll_rad': math.pi, 'pitch_rad': math.pi,
    'yaw_rad': 1e3, 'u_m_s': 10.0, 'v_m_s': 10.0, 'w_m_s': 10.0, 'p_rad_s': 50.0,
    'q_rad_s': 50.0, 'r_rad_s': 50.0, 'servo_rad': math.radians(90.0),
    'servo_cmd_rad': math.radians(90.0), 'current_north_m_s': 10.0, 'current_east_m_s': 10.0,
    'current_down_m_s': 10.0,
}
# what the fit needs, and the topics that can give it
NEEDS = {
    'heading': (topics.ODOM, topics.IMU),
    'servo angle': (topics.TAIL_STATE, topics.SERVO_MEASURED),
}


class FitInputError(RoboSalmonError):
    """A recording the fit cannot use at all (exit 2): the message says what is missing and
    what was found."""


@dataclass(frozen=True)
class Recording:
    """One bag's signals on its tick grid (``table[:, COLUMN[name]]``, NaN where a stream gave
    nothing); yaw is unwrapped."""

    path: Path
    namespace: str
    tick_s: float
    table: Array = field(repr=False)
    has_pose: bool  # odom recorded: position and surge are compared too
    servo_topic: str
    # the servo's own streams at their own stamps (s from the grid's start), for a servo fit:
    # the setpoint (tail/servo_setpoint, else tail/state's) and the arm angle as the pot
    # measured it (tail/servo_measured, vehicle and HIL; else tail/state's)
    setpoint_series: tuple[Array, Array] = field(repr=False)
    servo_series: tuple[Array, Array] = field(repr=False)
    setpoint_topic: str | None
    problems: tuple[str, ...]

    @property
    def n(self) -> int:
        return int(self.table.shape[0])

    def column(self, name: str) -> Array:
        return self.table[:, COLUMN[name]]

    @property
    def t_s(self) -> Array:
        return self.column('t_s')

    @property
    def name(self) -> str:
        return self.path.name if self.path.name not in ('', 'bag') else str(self.path)


def _unwrapped(yaw: Array) -> Array:
    """Yaw made continuous across +-pi (NaN gaps keep their place; each stretch restarts)."""
    out = yaw.copy()
    ok = np.isfinite(yaw)
    idx = np.nonzero(ok)[0]
    if idx.size:
        steps = ssa_array(np.diff(yaw[idx]))
        out[idx] = yaw[idx[0]] + np.concatenate(([0.0], np.cumsum(steps)))
    return out


def bag_path(path: Path) -> Path:
    """The bag a fit reads at ``path``: a run folder (robosalmon mission --out) stands for its
    bag."""
    path = Path(path)
    if (path / 'bag').is_dir() and not any(path.glob('*.mcap')):
        return path / 'bag'
    return path


def load_recording(path: Path, namespace: str | None = None) -> Recording:
    """Read one bag for the fit.

    Raises:
        FitInputError: no bag there, several vehicles and no namespace, or the heading or the
            servo angle missing (the message lists the topics found).
    """
    path = bag_path(path)
    try:
        bag = open_bag(path)
    except BagError as exc:
        raise FitInputError(f'{path}: {exc}') from None
    try:
        namespace = vehicle_scope(bag.topics, namespace, str(path))
    except BagError as exc:
        raise FitInputError(str(exc)) from None
    try:
        run = load_run(path, namespace)
    except BagError as exc:
        raise FitInputError(f'{path}: {exc}') from None
    found = ', '.join(f'{t.name} ({t.type}, {t.count})' for t in bag.topics.values()) or 'none'
    table = run.table.copy()
    problems = list(run.problems)
    for name, limit in PLAUSIBLE.items():
        column = table[:, COLUMN[name]]
        with np.errstate(invalid='ignore'):
            bad = ~np.isnan(column) & ~(np.abs(column) <= limit)
        if bad.any():
            first = float(table[int(np.argmax(bad)), COLUMN['t_s']])
            problems.append(f'{name}: {int(bad.sum())} samples beyond any measurement (|value| '
                            f'> {limit:g}, first at t = {first:.2f} s) set aside as missing')
            column[bad] = math.nan
    missing = []
    if not np.isfinite(table[:, COLUMN['yaw_rad']]).any():
        missing.append('the heading (odom or imu/data)')
    if not np.isfinite(table[:, COLUMN['servo_rad']]).any():
        missing.append('the servo angle (tail/state or tail/servo_measured)')
    where = f' in {namespace}' if namespace else ''
    if missing:
        damage = f'; the bag is damaged: {"; ".join(problems)}' if problems else ''
        raise FitInputError(f'{path}: {" and ".join(missing)} not recorded{where}; found: '
                            f'{found}{damage}')
    yaw = COLUMN['yaw_rad']
    table[:, yaw] = _unwrapped(table[:, yaw])
    own = set(topics.vehicle_topics(bag.topics, namespace))
    recorded = {n: t for n, t in bag.topics.items() if n in own}
    roles = {role.key: role for role in ROLES}
    servo = run.series.get('state') or run.series['measured']
    setpoint = pick_topic(recorded, roles['setpoint'])

    def stream(keys: tuple[str, ...], column: str) -> tuple[Array, Array]:
        for key in keys:
            series = run.series.get(key)
            if series is not None and column in series.values:
                values = series.values[column].copy()
                with np.errstate(invalid='ignore'):
                    ok = np.abs(values) <= PLAUSIBLE['servo_rad']
                return (series.stamps_ns[ok] - run.start_ns) / 1e9, values[ok]
        return np.zeros(0), np.zeros(0)

    return Recording(
        path=Path(path), namespace=namespace or '/', tick_s=1.0 / run.tick_hz, table=table,
        has_pose='odom' in run.series, servo_topic=servo.topic,
        setpoint_series=stream(('setpoint', 'state'), 'servo_cmd_rad'),
        servo_series=stream(('measured', 'state'), 'servo_rad'),
        setpoint_topic=setpoint.name if setpoint else None, problems=tuple(problems),
    )
