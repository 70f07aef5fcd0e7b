"""Geometry, mass, inertia and added mass against model.md §1.5 and §2 (V1, V2)."""

import math

import pytest

from robosalmon_ros.core.errors import ParameterError
from robosalmon_ros.core.params import VehicleParams, roll_damping_n_m_s, spheroid_added_mass
from robosalmon_ros.core.tail import tail_geometry


def test_v1_geometry() -> None:
    p = VehicleParams()
    assert p.length_m == 0.85
    assert p.mass_kg == 4.88
    g = tail_geometry(p)
    assert g.joint_count == 10
    tail_length = sum(g.link_lengths_m)
    assert tail_length == pytest.approx(0.40)
    assert tail_length / p.length_m == pytest.approx(0.47, abs=0.01)
    assert g.neutral_tendon_m == pytest.approx(0.05025, abs=1e-5)
    assert g.pivot_to_anchor_m == pytest.approx(0.02121, abs=1e-5)
    assert g.joint_tendon_m == pytest.approx(0.030, abs=1e-9)


def test_inertia_and_drag_coefficient() -> None:
    p = VehicleParams()
    ix, iy, iz = p.inertia_kg_m2
    assert ix == pytest.approx(0.0067, abs=5e-5)
    assert iy == iz == pytest.approx(0.297, abs=5e-4)
    assert p.drag_coefficient == pytest.approx(0.2297, abs=2e-4)
    assert p.virtual_mass_kg_m == pytest.approx(11.31, abs=0.01)


def test_spheroid_added_mass_matches_reference_numbers() -> None:
    am = spheroid_added_mass(VehicleParams())
    assert am.eccentricity == pytest.approx(0.99238, abs=1e-4)
    assert am.alpha0 == pytest.approx(0.05562, abs=2e-4)
    assert am.beta0 == pytest.approx(0.97219, abs=2e-4)
    assert am.x_udot == pytest.approx(-0.140, abs=2e-3)
    assert am.y_vdot == am.z_wdot == pytest.approx(-4.616, rel=0.01)
    assert am.n_rdot == am.m_qdot == pytest.approx(-0.1508, rel=0.01)
    # MSS form of N_rdot gives the same number
    e, a0, b0 = am.eccentricity, am.alpha0, am.beta0
    k_prime = e**4 * (b0 - a0) / ((2 - e * e) * (2 * e * e - (2 - e * e) * (b0 - a0)))
    a, b = 0.425, 0.0524
    m_f = 4 / 3 * math.pi * 1000 * a * b * b
    assert am.n_rdot == pytest.approx(-k_prime * m_f * (a * a + b * b) / 5, rel=1e-9)


def test_v2_centre_of_buoyancy_above_cg_gives_stable_roll() -> None:
    p = VehicleParams()
    assert p.cob_z_m == pytest.approx(-0.02)
    assert p.buoyancy_n >= p.weight_n
    assert roll_damping_n_m_s(p) > 0.0
    with pytest.raises(ParameterError, match='above the CG'):
        VehicleParams(cob_z_m=0.02)


@pytest.mark.parametrize('kwargs', [{'mass_kg': float('nan')}, {'length_m': -1.0},
                                    {'semi_axis_b_m': 0.5}, {'k_d': 0.0}])
def test_bad_vehicle_parameters_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ParameterError):
        VehicleParams(**kwargs)
