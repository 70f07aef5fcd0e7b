"""Servo model parameters and the pulse-width mapping (model.md §3.1, hardware.md §3).

Hitec HS-5645MG: DC motor + 200:1 gearbox, driven by a position PID that emulates the servo's own
controller. Three gain profiles:

* ``default``: physically plausible, K_d = 0.3 V s/rad (model.md §3.1 b).
* ``thesis``: the printed 30/32/23 (eq. 3.35) read in the thesis's units: the thesis works in
  degrees of arm angle (its PWM map is 0.1 deg/us), so K_p = 30 V/deg and K_i = 23 V/(deg s),
  while the rate term acts on the measured arm rate in rad/s (the potentiometer's difference,
  also the motor-speed estimate of §3.1), K_d = 32 V s/rad. This gives the response the thesis
  describes: a 30 deg step with slight overshoot (0.3 %) and a 0.08 s rise, the 1 Hz +-20 deg
  gait tracked with frame-held setpoints. No reading of all three gains in one unit can: the PD
  zero -K_p/K_d = -0.94 1/s then dominates whatever the plant's scaling (arm or motor side,
  with or without the gear ratio or the load torque), as ``thesis_si`` shows.
* ``thesis_si``: the three gains in SI (V/rad ...), the audit reading of model.md §3.1: a 30 deg
  step peaks at 38.3 deg (27.5 %), the held gait reaches a sixth of its amplitude.

Both thesis readings need integration steps of 1 ms or less.
"""

import math
from dataclasses import dataclass

from robosalmon_ros.core.errors import ParameterError, require_positive
from robosalmon_ros.core.jit import jit

_PER_DEG = 180.0 / math.pi  # a gain per degree, in per radian
SERVO_PROFILES: dict[str, tuple[float, float, float]] = {
    # (K_p V/rad, K_d V s/rad, K_i V/(rad s))
    'default': (30.0, 0.3, 23.0),
    'thesis': (30.0 * _PER_DEG, 32.0, 23.0 * _PER_DEG),
    'thesis_si': (30.0, 32.0, 23.0),
}
SMALL_STEP_PROFILES = ('thesis', 'thesis_si')  # they need dt <= THESIS_PROFILE_MAX_DT_S
THESIS_PROFILE_MAX_DT_S = 0.001


@dataclass(frozen=True)
class ServoParams:
    """DC-motor, gearbox and position-loop parameters, SI (model.md §2)."""

    profile: str = 'default'
    # a gain given here replaces the profile's (a fitted servo: robosalmon fit)
    kp_v_rad: float | None = None
    kd_v_s_rad: float | None = None
    ki_v_rad_s: float | None = None
    supply_v: float = 6.0
    gear_ratio: float = 200.0
    k_e_v_s_rad: float = 0.00515  # = K_t in N m/A
    resistance_ohm: float = 4.0
    inductance_h: float = 1.0e-3  # documented only: the electrical part is algebraic
    motor_inertia_kg_m2: float = 1.0e-7
    load_inertia_kg_m2: float = 2.0e-4
    viscous_n_m_s_rad: float = 1.0e-7
    gear_efficiency: float = 0.77

    def __post_init__(self) -> None:
        if self.profile not in SERVO_PROFILES:
            raise ParameterError(
                f'servo profile {self.profile!r} unknown; choose one of {sorted(SERVO_PROFILES)}'
            )
        require_positive(self, 'servo parameter', 'supply_v', 'gear_ratio', 'k_e_v_s_rad',
                         'resistance_ohm', 'motor_inertia_kg_m2', 'gear_efficiency')
        for name in ('kp_v_rad', 'kd_v_s_rad', 'ki_v_rad_s'):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ParameterError(f'servo gain {name} must be finite and >= 0, got {value}')

    @property
    def gains(self) -> tuple[float, float, float]:
        """(K_p, K_d, K_i): the profile's, each replaced by its override when one is given."""
        kp, kd, ki = SERVO_PROFILES[self.profile]
        return (kp if self.kp_v_rad is None else self.kp_v_rad,
                kd if self.kd_v_s_rad is None else self.kd_v_s_rad,
                ki if self.ki_v_rad_s is None else self.ki_v_rad_s)

    @property
    def total_inertia_kg_m2(self) -> float:
        """J_m = J_motor + J_load / (N_g^2 eta_g), at the motor shaft."""
        return self.motor_inertia_kg_m2 + self.load_inertia_kg_m2 / (
            self.gear_ratio**2 * self.gear_efficiency
        )

    @property
    def no_load_speed_rad_s(self) -> float:
        """Output-shaft speed at full supply with no load."""
        k = self.k_e_v_s_rad
        omega_m = self.supply_v * k / (k * k + self.resistance_ohm * self.viscous_n_m_s_rad)
        return omega_m / self.gear_ratio

    @property
    def stall_torque_n_m(self) -> float:
        """Output-shaft stall torque at full supply."""
        return (
            self.k_e_v_s_rad * self.supply_v / self.resistance_ohm
            * self.gear_ratio * self.gear_efficiency
        )


@dataclass(frozen=True)
class PulseMapping:
    """Servo pulse width <-> arm angle, linear about neutral, with the calibrated limits.

    Defaults follow the Hitec convention (1500 us neutral, about 0.1 deg per us); the bench
    calibration (config/servo_calibration.yaml) replaces them.
    """

    neutral_us: float = 1500.0
    us_per_rad: float = 1.0 / math.radians(0.1)
    min_us: float = 1050.0
    max_us: float = 1950.0

    def __post_init__(self) -> None:
        values = (self.neutral_us, self.us_per_rad, self.min_us, self.max_us)
        if not all(math.isfinite(v) for v in values):
            raise ParameterError('pulse mapping values must be finite')
        if self.us_per_rad == 0.0:
            raise ParameterError('us_per_rad must not be zero')
        if not self.min_us < self.neutral_us < self.max_us:
            raise ParameterError('pulse limits must satisfy min_us < neutral_us < max_us')

    def angle_to_pulse_us(self, angle_rad: float) -> float:
        """Pulse width for an arm angle, clamped to [min_us, max_us]; NaN maps to neutral."""
        if not math.isfinite(angle_rad):
            return self.neutral_us
        pulse = self.neutral_us + self.us_per_rad * angle_rad
        return min(self.max_us, max(self.min_us, pulse))

    def pulse_to_angle_rad(self, pulse_us: float) -> float:
        """Arm angle for a pulse width (not clamped)."""
        return (pulse_us - self.neutral_us) / self.us_per_rad

    @property
    def angle_limits_rad(self) -> tuple[float, float]:
        """(lowest, highest) arm angle the calibrated pulse limits allow."""
        a = self.pulse_to_angle_rad(self.min_us)
        b = self.pulse_to_angle_rad(self.max_us)
        return min(a, b), max(a, b)


@dataclass(frozen=True)
class ServoState:
    """The servo alone (no tail load): arm angle (rad), rate (rad/s), position-loop integral
    (rad s), electrical energy drawn (J)."""

    angle_rad: float = 0.0
    rate_rad_s: float = 0.0
    integral_rad_s: float = 0.0
    energy_j: float = 0.0


def servo_step(params: ServoParams, state: ServoState, setpoint_rad: float | None, dt_s: float,
               n_sub: int = 5, stops_rad: tuple[float, float] | None = None) -> ServoState:
    """Advance the servo of model.md §3.1 (the kernel's equations, without the tail's load) by
    ``dt_s`` in ``n_sub`` semi-implicit Euler steps. ``setpoint_rad`` None: limp (no drive, the
    loop integral is cleared). ``stops_rad``: mechanical end stops that stop the arm dead.

    This is what the board emulator's servo runs, and what robosalmon fit replays a recorded
    setpoint through; the plant integrates the same loop inside its kernel with the tail
    attached.
    """
    kp, kd, ki = params.gains
    low, high = stops_rad if stops_rad is not None else (-math.inf, math.inf)
    angle, rate, integral, energy = servo_advance(
        kp, kd, ki, params.supply_v, params.gear_ratio, params.k_e_v_s_rad,
        params.resistance_ohm, params.total_inertia_kg_m2, params.viscous_n_m_s_rad,
        state.angle_rad, state.rate_rad_s, state.integral_rad_s, state.energy_j,
        0.0 if setpoint_rad is None else setpoint_rad, setpoint_rad is None, dt_s / n_sub,
        n_sub, low, high)
    return ServoState(angle, rate, integral, energy)


@jit
def servo_advance(kp: float, kd: float, ki: float, vs: float, gear: float, k_e: float,
                  resistance: float, inertia: float, viscous: float, angle: float, rate: float,
                  integral: float, energy: float, setpoint: float, limp: bool, h: float,
                  n_sub: int, stop_low: float, stop_high: float
                  ) -> tuple[float, float, float, float]:
    """``n_sub`` semi-implicit Euler steps of ``h`` of :func:`servo_step` (compiled: a fit's
    servo replay takes it a hundred thousand times)."""
    for _ in range(n_sub):
        if limp:
            volt, integral = 0.0, 0.0
        else:
            err = setpoint - angle
            v_unsat = kp * err - kd * rate + ki * integral
            volt = min(vs, max(-vs, v_unsat))
            if not ((v_unsat > vs and err > 0.0) or (v_unsat < -vs and err < 0.0)):
                integral += err * h
        omega_m = gear * rate
        current = (volt - k_e * omega_m) / resistance
        omega_m_dot = (k_e * current - viscous * omega_m) / inertia
        rate += h * omega_m_dot / gear
        angle += h * rate
        energy += h * volt * current
        if angle < stop_low or angle > stop_high:
            angle = min(stop_high, max(stop_low, angle))
            rate = 0.0
    return angle, rate, integral, energy
