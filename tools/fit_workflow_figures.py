"""The README's fit workflow, end to end, with its figures (docs/fit/*.png) and figures printed.

1. Two recordings on the ROS graph (`robosalmon mission`) of a vehicle that is not the default
   one (config/models/tank_example.yaml): the square mission, and an open-loop manoeuvre held
   out of the fit; the test's sensor noise added to both (test/fit_helpers.py).
2. `robosalmon fit` on the square's bag.
3. The held-out manoeuvre replayed with the shipped model and with the fitted one.
4. `robosalmon identify --model fit.yaml --write tuned.yaml`, and the 45 deg PID heading step
   of the fitted vehicle with the shipped gains and with the retuned ones.

Run: .venv/bin/python tools/fit_workflow_figures.py [--out docs/fit]  (about two minutes)
"""

import argparse
import base64
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
TANK = REPO / 'config' / 'models' / 'tank_example.yaml'
HELD_OUT = {
    'duration_s': 60.0, 'controller': {'type': 'none'}, 'initial': {'u_m_s': 0.15},
    'offset_schedule': [{'t_s': 10.0, 'offset_deg': 8.0}, {'t_s': 25.0, 'offset_deg': -6.0},
                        {'t_s': 40.0, 'offset_deg': 0.0}],
}


def run(*words: str, env: dict[str, str]) -> str:
    done = subprocess.run([str(ROBOSALMON), *words], env=env, capture_output=True, text=True,
                          timeout=1200, check=False)
    if done.returncode != 0:
        raise SystemExit(f'robosalmon {words[0]} failed:\n{done.stdout}\n{done.stderr}')
    return done.stdout


def heading_figure(path: Path, lines: list[tuple[Any, Any, str]], title: str,
                   measured: tuple[Any, Any] | None = None, level_deg: float | None = None
                   ) -> None:
    """Headings (deg) against time, one line per (t, heading, label)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.2))
    if measured is not None:
        ax.plot(*measured, '.', ms=1.5, color='0.5', label='measured')
    for t, heading, label in lines:
        ax.plot(t, heading, lw=1.3, label=label)
    if level_deg is not None:
        ax.axhline(level_deg, color='0.6', lw=0.8)
    ax.set_xlabel('t (s)')
    ax.set_ylabel('heading (deg)')
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default=str(REPO / 'docs' / 'fit'))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(REPO / 'test'))
    from fit_helpers import noisy_copy

    from robosalmon_ros.core.runner import run_scenario
    from robosalmon_ros.fit.estimate import FitProblem, fit_parameters, prepare
    from robosalmon_ros.fit.recording import load_recording
    from robosalmon_ros.fit.segments import Segment
    from robosalmon_ros.interface.config import load_scenario, scenario_from_mapping

    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        env = dict(os.environ, ROS_LOG_DIR=str(tmp / 'roslog'),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
                   FASTDDS_DEFAULT_PROFILES_FILE=str(REPO / 'config' / 'fastdds.xml'))
        held = tmp / 'held_out.yaml'
        held.write_text(yaml.safe_dump(HELD_OUT))
        for label, scenario in (('square', REPO / 'config/scenarios/square_mission.yaml'),
                                ('held_out', held)):
            run('mission', str(scenario), '--model', str(TANK), '--out', str(tmp / label),
                '--domain-id', '93', env=env)
            noisy_copy(tmp / label / 'bag', tmp / f'{label}_noisy', 7)
        print(run('fit', str(tmp / 'square_noisy'), '--out', str(tmp / 'fit'), env=env))
        fit_yaml = tmp / 'fit' / 'fit.yaml'
        fitted = yaml.safe_load(fit_yaml.read_text())
        # two segments of the report, as it draws them
        page = (tmp / 'fit' / 'report.html').read_text()
        images = [part.split('"', 1)[0] for part in page.split('base64,')[1:]]
        # the start from rest (what separates eta_T from k_D) and the first heading step
        for index in (0, 3):
            (out / f'segment_{index}.png').write_bytes(base64.b64decode(images[index]))

        # the held-out manoeuvre, open loop, from its first sample
        rec = load_recording(tmp / 'held_out_noisy')
        seg = Segment(0, 'mission', 0, rec.n, 0.0, float(rec.t_s[-1]))
        curves = {}
        for label, values in (('shipped model', {}), ('fitted model', fitted['model'])):
            base = scenario_from_mapping({'model': values})
            params = fit_parameters(['eta_t'], base.resolved)
            problem = FitProblem([prepare(rec, seg)], params, base.resolved, base.thrust_model,
                                 base.dt_s)
            replay = problem.replays([float(base.resolved['model']['eta_t'])])[0]
            error = problem.errors([float(base.resolved['model']['eta_t'])])[0]['heading']
            curves[label] = (replay[:, 2], math.degrees(float(np.sqrt(np.mean(error**2)))))
        lines = [(rec.t_s, np.degrees(yaw), f'{label} (RMS {rms:.1f} deg)')
                 for label, (yaw, rms) in curves.items()]
        heading_figure(out / 'held_out.png', lines, 'held-out open-loop manoeuvre (offset 8, '
                       '-6, 0 deg), replayed', measured=(rec.t_s, np.degrees(
                           rec.column('yaw_rad'))))
        print('held-out heading RMS: ' + ', '.join(f'{k} {v[1]:.2f} deg'
                                                    for k, v in curves.items()))

        # retuned gains on the fitted vehicle
        tuned = tmp / 'tuned.yaml'
        print(run('identify', '--model', str(fit_yaml), '--write', str(tuned), env=env))
        step = REPO / 'config' / 'scenarios' / 'heading_step_45_pid.yaml'
        lines = []
        for label, model_file in (('shipped gains', fit_yaml), ('retuned gains', tuned)):
            result = run_scenario(load_scenario(step, model_file))
            yaw = np.degrees(result.column('yaw_rad'))
            peak = float(np.max(yaw))
            lines.append((result.column('t_s'), yaw, f'{label} (peak {peak:.1f} deg)'))
            print(f'45 deg PID step on the fitted vehicle, {label}: peak {peak:.2f} deg')
        heading_figure(out / 'retuned_step.png', lines,
                       '45 deg heading step of the fitted vehicle, PID', level_deg=45.0)
        from robosalmon_ros.core.metrics import summarize

        for name in ('heading_step_20_pid', 'heading_step_45_pid', 'heading_step_90_pid',
                     'heading_step_20_smc', 'heading_step_45_smc', 'heading_step_90_smc'):
            cells = []
            for model_file in (fit_yaml, tuned):
                result = run_scenario(load_scenario(REPO / 'config' / 'scenarios' /
                                                    f'{name}.yaml', model_file))
                summary = summarize(result)
                final = math.degrees(float(result.column('yaw_rad')[-1]))
                settling = summary['settling_time_s']
                cells.append(f'overshoot {summary["overshoot_deg"]:.1f} deg, settling '
                             f'{"-" if settling is None else f"{settling:.1f} s"}, final '
                             f'{final:.2f} deg')
            print(f'{name}: shipped gains {cells[0]}; retuned {cells[1]}')
        print(f'fit.yaml model: {fitted["model"]}')
        print(f'tuned controller: {yaml.safe_load(tuned.read_text())["controller"]["pid"]}')
        print(f'figures in {out}')


if __name__ == '__main__':
    main()
