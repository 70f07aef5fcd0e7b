"""Rigid body, hydrodynamics, current and thrust consistency (model.md §1, §4.1, §7.3, §8.2)."""

import math

import numpy as np
import pytest

from robosalmon_ros.core import kernel
from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.core.plant import PlantState, build_plant_model, plant_step

TICK = 0.02


def kinetic_plus_potential(model_params: np.ndarray, x: np.ndarray) -> float:
    m_diag = model_params[kernel.P_M11:kernel.P_M11 + 6]
    nu = x[6:12]
    bg = -model_params[kernel.P_ZB] * model_params[kernel.P_BUOY]
    return float(0.5 * np.sum(m_diag * nu * nu) + bg * (1.0 - math.cos(x[3]) * math.cos(x[4])))


@pytest.mark.parametrize('nu0', [
    (0.3, 0.05, 0.0, 0.0, 0.0, 0.2),  # horizontal plane
    (0.25, -0.04, 0.03, 0.4, -0.1, 0.15),  # all six degrees of freedom
])
def test_energy_never_increases_without_forcing(nu0: tuple[float, ...]) -> None:
    """Check (iv): tau = 0, no current: kinetic (+ restoring potential) energy never grows."""
    model = build_plant_model(tail_forces=False)
    x = np.zeros(kernel.N_STATE)
    x[6:12] = nu0
    state = PlantState(0.0, x)
    energy = [kinetic_plus_potential(model.params, state.x)]
    for _ in range(1500):
        state = plant_step(model, state, 0.0, np.zeros(3), TICK, 4)
        energy.append(kinetic_plus_potential(model.params, state.x))
    e = np.array(energy)
    assert np.all(np.diff(e) <= 1e-9 * e[0])
    assert e[-1] < 0.5 * e[0]  # the drag really dissipates


@pytest.mark.parametrize(('axis', 'final_deg'), [(3, 0.5), (4, 7.5)])
def test_v2_roll_and_pitch_return_upright(axis: int, final_deg: float) -> None:
    """Statically stable roll and pitch: the restoring moment swings the vehicle back and the
    swing decays (roll has linear damping; pitch only the quadratic cross-flow drag)."""
    model = build_plant_model(tail_forces=False)
    x = np.zeros(kernel.N_STATE)
    x[axis] = math.radians(15.0)
    state = PlantState(0.0, x)
    angles = []
    for _ in range(round(60 / TICK)):
        state = plant_step(model, state, 0.0, np.zeros(3), TICK, 4)
        angles.append(state.x[axis])
    swing = np.degrees(np.abs(np.array(angles))).reshape(12, -1).max(axis=1)
    assert np.all(np.diff(swing) <= 1e-9)
    assert swing[-1] < final_deg
    assert min(angles) < 0.0  # it swings through upright: the moment restores


def test_relative_velocity_vehicle_carried_by_current() -> None:
    """With nu_r = 0 a spinning body keeps the current's ground velocity (the M_A nu_c term)."""
    model = build_plant_model(tail_forces=False)
    current = np.array([0.04, 0.08, 0.0])  # NED
    x = np.zeros(kernel.N_STATE)
    x[5] = 0.3
    c, s = math.cos(x[5]), math.sin(x[5])
    x[6], x[7] = c * current[0] + s * current[1], -s * current[0] + c * current[1]
    x[11] = 0.3
    state = PlantState(0.0, x)
    start = state.x[:2].copy()
    for _ in range(round(20 / TICK)):
        state = plant_step(model, state, 0.0, current, TICK, 4)
    assert abs(state.x[11]) < 0.3  # the spin is damped
    assert np.allclose(state.x[:2] - start, current[:2] * 20.0, atol=1e-6)


def test_vehicle_at_rest_drifts_to_current_speed() -> None:
    model = build_plant_model(tail_forces=False)
    current = np.array([0.0, 0.1, 0.0])
    state = PlantState(0.0, np.zeros(kernel.N_STATE))
    for _ in range(round(200 / TICK)):
        state = plant_step(model, state, 0.0, current, TICK, 4)
    # broadside cross-flow drag is quadratic: the relative speed decays like 1/t
    assert state.x[7] == pytest.approx(0.1, abs=0.01)


def mean_thrust(amplitude_deg: float, speed: float, thrust_model: str) -> tuple[float, float]:
    """Cycle-mean reactive surge force over a prescribed sinusoidal servo motion at speed U,
    and the small-amplitude prediction (m_v/2)(<h_dot^2> - U^2 <tan^2 phi>)."""
    vehicle = VehicleParams()
    model = build_plant_model(vehicle, thrust_model=thrust_model)
    omega = 2 * math.pi
    amp = math.radians(amplitude_deg)
    aux = np.empty(kernel.N_AUX)
    x = np.zeros(kernel.N_STATE)
    x[6] = speed
    thrust, h_dot_sq, tan_sq = [], [], []
    for t in np.linspace(0.0, 1.0, 2001)[:-1]:
        x[kernel.S_BETA] = amp * math.sin(omega * t)
        x[kernel.S_BETA_DOT] = amp * omega * math.cos(omega * t)
        kernel.evaluate(x, model.params, model.table, 0.0, 0.0, np.zeros(3), aux)
        thrust.append(aux[kernel.A_XT_RAW])
        h_dot_sq.append(aux[kernel.A_TIP_Y_DOT] ** 2)
        tan_sq.append(math.tan(aux[kernel.A_FIN]) ** 2)
    mv = vehicle.virtual_mass_kg_m
    predicted = 0.5 * mv * (np.mean(h_dot_sq) - speed**2 * np.mean(tan_sq))
    return float(np.mean(thrust)), float(predicted)


@pytest.mark.parametrize('amplitude_deg', [5.0, 10.0])
@pytest.mark.parametrize('speed', [0.05, 0.1, 0.19])
def test_large_amplitude_thrust_reduces_to_small_amplitude(amplitude_deg: float, speed: float
                                                           ) -> None:
    """Check (v): for beta_A <= 10 deg the Lighthill 1971 mean thrust equals the 1960 form."""
    large, predicted = mean_thrust(amplitude_deg, speed, 'large_amplitude')
    small, _ = mean_thrust(amplitude_deg, speed, 'small_amplitude')
    assert large == pytest.approx(predicted, rel=0.05)
    assert small == pytest.approx(predicted, rel=1e-3)


def test_thrust_vanishes_at_the_small_amplitude_speed_limit() -> None:
    # T = (m_v/4)(w^2 h0^2 - U^2 tan^2 phi0) = 0 at U = w h0 / tan(phi0) (in-phase bending)
    amp = math.radians(5.0)
    model = build_plant_model()
    out = np.zeros(model.table.shape[1])
    kernel.tail_lookup(model.table, model.params, amp, out)
    h0, phi0 = out[2], out[4]
    u_zero = 2 * math.pi * h0 / math.tan(phi0)
    thrust, _ = mean_thrust(5.0, u_zero, 'small_amplitude')
    # not exactly zero: the tendon map is not exactly sinusoidal in time
    assert abs(thrust) < 0.01 * mean_thrust(5.0, 0.0, 'small_amplitude')[0]
