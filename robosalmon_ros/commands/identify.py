"""``robosalmon identify [--model FILE] [--write [FILE]]``: the identified steering model and the
designed gains, written to config/identified_model.yaml (the home of the default PID gains); with
``--model`` (robosalmon fit's fit.yaml), identified on that model and written as an overlay to
the FILE given (the shipped files change only without ``--model``)."""

import argparse
import sys
from pathlib import Path
from typing import Any

from robosalmon_ros.commands.common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, model_file_arg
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
    e = identified.e_vector
    rows = '\n'.join(f'  - [{r[0]:.6f}, {r[1]:.6f}, {r[2]:.6f}]' for r in a)
    return (
        '# Linear steering model identified from the simulator at the cruise gait '
        f'({GAIT_FREQUENCY_HZ:g} Hz, {GAIT_AMPLITUDE_DEG:g} deg),\n'
        '# written by `robosalmon identify --write` (robosalmon_ros/commands/identify.py).\n'
        '# pid_design holds the default PID gains (scenario key controller.pid; this file is\n'
        '# their one home), designed on K and T + tau_f (the recoil filter);\n'
        '# the SMC gains are designed at load time on A and b from controller.smc.poles.\n'
        '# x_dot = A x + b delta + e delta_dot: A from kicks of r and v, b and e (the offset-\n'
        "# rate term, the tail's paddling) from a random offset sequence; K and T: the yaw mode.\n"
        f'nomoto_k: {identified.nomoto_k:.6f}        # 1/s\n'
        f'nomoto_t_s: {identified.nomoto_t:.6f}      # s\n'
        f'speed_m_s: {identified.speed_m_s:.6f}\n'
        'a_matrix:                # x = [v, r, psi], NED/FRD\n'
        f'{rows}\n'
        f'b_vector: [{b[0]:.6f}, {b[1]:.6f}, {b[2]:.6f}]\n'
        f'e_vector: [{e[0]:.6f}, {e[1]:.6f}, {e[2]:.6f}]\n'
        'pid_design:               # pole placement on the Nomoto model\n'
        f'  omega_n: {design.pid_omega_n}\n'
        f'  zeta: {design.pid_zeta}\n'
        f'  kp: {design.pid.kp:.6f}\n'
        f'  ki: {design.pid.ki:.6f}\n'
        f'  kd: {design.pid.kd:.6f}\n'
    )


def default_design(identified: IdentifiedModel,
                   controller: dict[str, Any] | None = None) -> Design:
    """The gains designed on ``identified`` with the recoil filter and the SMC's poles, eta and
    phi of a resolved controller section (default: config/defaults.yaml's, their one home)."""
    from robosalmon_ros.core.identify import design_defaults
    from robosalmon_ros.interface.config import load_defaults

    controller = controller or load_defaults()['controller']
    smc = controller['smc']
    return design_defaults(identified, float(controller['filter_tau_s']),
                           (float(smc['poles'][0]), float(smc['poles'][1])), float(smc['eta']),
                           float(smc['phi']))


def write_identified_yaml(path: Path, identified: IdentifiedModel, design: Design) -> None:
    """Write identified_model.yaml (the PID defaults are its pid_design: nothing else changes)."""
    path.write_text(identified_yaml(identified, design), encoding='utf-8')


def overlay_yaml(model_file: Path, model_keys: dict[str, Any], identified: IdentifiedModel,
                 design: Design, command_line: list[str]) -> str:
    """The text of ``identify --model FILE --write OUT``: the model file's model keys and a
    controller section (PID gains and the steering model SMC and ISMC are designed on)."""
    import yaml

    from robosalmon_ros.bag.run_output import json_safe, provenance

    doc = {
        'model': model_keys,
        'controller': {
            'pid': {'kp': design.pid.kp, 'ki': design.pid.ki, 'kd': design.pid.kd},
            'steering': {
                'nomoto_k': identified.nomoto_k, 'nomoto_t_s': identified.nomoto_t,
                'speed_m_s': identified.speed_m_s,
                'a_matrix': [v for row in identified.a_matrix for v in row],
                'b_vector': list(identified.b_vector), 'e_vector': list(identified.e_vector),
            },
        },
        'identify': {
            'model_file': str(model_file),
            'pid_design': {'omega_n': design.pid_omega_n, 'zeta': design.pid_zeta},
            'smc_design': {'k': list(design.smc.k), 'h': list(design.smc.h),
                           'hb': design.smc.hb},
            'provenance': provenance({'model': model_keys}, command_line),
        },
    }
    header = ('# Gains designed by `robosalmon identify --model` on the steering model '
              'identified with\n'
              "# the model file's model keys: a model file for robosalmon sim/mission --model "
              'and a\n'
              "# study's base_model: (its model: and controller: overlay the scenario's).\n")
    return header + yaml.safe_dump(json_safe(doc), sort_keys=False, width=99,
                                         default_flow_style=None)


def cmd_identify(args: argparse.Namespace) -> int:
    """robosalmon identify [--model FILE] [--write [FILE]]: identify the steering model and
    design the gains; exit 2 on a bad model file or --model with --write and no FILE, 1 when
    the model cannot be identified."""
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.core.identify import identify_cruise_model
    from robosalmon_ros.core.runner import scenario_plant_model
    from robosalmon_ros.interface.config import config_dir, load_model_overlay, load_scenario

    try:
        model_file = model_file_arg(args.model)
        if model_file is not None and args.write == '-':
            raise ValueError('with --model, --write needs a FILE: the shipped config files '
                             'change only without --model')
        scenario = load_scenario(None, model_file)
        overlay = load_model_overlay(model_file) if model_file is not None else {}
    except (RoboSalmonError, ValueError) as exc:
        print(f'robosalmon identify: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        model = identify_cruise_model(scenario_plant_model(scenario))
        design = default_design(model, dict(scenario.resolved['controller']))
    except RoboSalmonError as exc:
        print(f'robosalmon identify: {exc}', file=sys.stderr)
        return EXIT_FAILED
    if model_file is not None:
        print(f'model file          {model_file}')
    print(f'cruise speed        {model.speed_m_s:.4f} m/s')
    print(f'Nomoto K            {model.nomoto_k:.4f} 1/s')
    print(f'Nomoto T            {model.nomoto_t:.4f} s')
    print('A (x = [v, r, psi])')
    for row in model.a_matrix:
        print('   ' + '  '.join(f'{v:9.4f}' for v in row))
    print('b                   ' + '  '.join(f'{v:.4f}' for v in model.b_vector))
    print('e (offset rate)     ' + '  '.join(f'{v:.4f}' for v in model.e_vector))
    print(f'PID design          kp = {design.pid.kp:.4f}, ki = {design.pid.ki:.4f}, '
          f'kd = {design.pid.kd:.4f}')
    smc = design.smc
    print(f'SMC design          k = [{smc.k[0]:.4f}, {smc.k[1]:.4f}, 0], '
          f'h = [{smc.h[0]:.4f}, {smc.h[1]:.4f}, 1], h^T b = {smc.hb:.4f}')
    if args.write and model_file is not None:
        target = Path(args.write)
        try:
            target.write_text(overlay_yaml(model_file, overlay.get('model', {}), model, design,
                                           args.command_line), encoding='utf-8')
        except OSError as exc:
            print(f'robosalmon identify: cannot write {target}: {exc.strerror or exc}',
                  file=sys.stderr)
            return EXIT_FAILED
        print(f'wrote {target}')
    elif args.write:
        from robosalmon_ros.commands.identify import write_identified_yaml
        from robosalmon_ros.interface.reference import write_generated

        target = Path(args.write) if args.write != '-' else config_dir() / 'identified_model.yaml'
        write_identified_yaml(target, model, design)
        print(f'wrote {target}')
        if target.name == 'identified_model.yaml' and (target.parent / 'defaults.yaml').is_file():
            # the files derived from the gains (sim.yaml, the README's reference) follow them
            for path in write_generated(target.parent):
                print(f'wrote {path}')
    return EXIT_OK
