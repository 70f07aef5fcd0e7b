"""``robosalmon identify [--write [FILE]]``: the identified steering model and the designed gains,
written to config/identified_model.yaml (the home of the default PID gains)."""

from pathlib import Path

from robosalmon_ros.core.identify import (
    GAIT_AMPLITUDE_DEG,
    GAIT_FREQUENCY_HZ,
    Design,
)
from robosalmon_ros.core.scenario import IdentifiedModel


def identified_yaml(identified: IdentifiedModel, design: Design) -> str:
    """The text of config/identified_model.yaml."""
    a = identified.a_matrix
    b = identified.b_vector
    rows = '\n'.join(f'  - [{r[0]:.6f}, {r[1]:.6f}, {r[2]:.6f}]' for r in a)
    return (
        '# Linear steering model identified from the simulator at the cruise gait '
        f'({GAIT_FREQUENCY_HZ:g} Hz, {GAIT_AMPLITUDE_DEG:g} deg),\n'
        '# written by `robosalmon identify --write` (robosalmon_ros/commands/identify.py).\n'
        '# pid_design holds the default PID gains (scenario key controller.pid; this file is\n'
        '# their one home), designed on K and T + tau_f (the recoil filter);\n'
        '# the SMC gains are designed at load time on A and b from controller.smc.poles.\n'
        f'nomoto_k: {identified.nomoto_k:.6f}        # 1/s\n'
        f'nomoto_t_s: {identified.nomoto_t:.6f}\n'
        f'speed_m_s: {identified.speed_m_s:.6f}\n'
        'a_matrix:                # x = [v, r, psi], NED/FRD\n'
        f'{rows}\n'
        f'b_vector: [{b[0]:.6f}, {b[1]:.6f}, {b[2]:.6f}]\n'
        'pid_design:               # pole placement on the Nomoto model\n'
        f'  omega_n: {design.pid_omega_n}\n'
        f'  zeta: {design.pid_zeta}\n'
        f'  kp: {design.pid.kp:.6f}\n'
        f'  ki: {design.pid.ki:.6f}\n'
        f'  kd: {design.pid.kd:.6f}\n'
    )


def write_identified_yaml(path: Path, identified: IdentifiedModel, design: Design) -> None:
    """Write identified_model.yaml (the PID defaults are its pid_design: nothing else changes)."""
    path.write_text(identified_yaml(identified, design), encoding='utf-8')
