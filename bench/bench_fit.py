"""Benchmark of `robosalmon fit`: a 3-parameter fit on 5 minutes of recording.

The recording: `robosalmon mission` (the ROS graph, recorded to MCAP) of 300 s of heading steps
with a vehicle that is not the default one (eta_T 0.26, k_D 4.2, tendon bias 1.5 deg), then the
test's measurement noise added (test/fit_helpers.py). Prints, measured in this run (the
machine's speed drifts, so every figure has its baseline from the same run):
* the fit of eta_t, k_d, tendon_bias_deg in process (segments prepared, least squares,
  statistics; no report), its evaluations, and its ratio to one closed-loop simulation of the
  same 300 s on the pure core (`run_scenario`, what `robosalmon sim` runs);
* one replay of every segment (one residual evaluation) against the same simulation;
* the whole `robosalmon fit` process (reading the bag, the fit, report.html) against the whole
  `robosalmon sim --no-plot` process of the same scenario.
Each round measures everything once; the medians of the rounds are the figures.

Run: .venv/bin/python bench/bench_fit.py [--rounds R]
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parent.parent
ROBOSALMON = REPO / '.venv' / 'bin' / 'robosalmon'
DURATION_S = 300.0
TRUTH = {'eta_t': 0.26, 'k_d': 4.2, 'tendon_bias_deg': 1.5}


def scenario_doc() -> dict[str, object]:
    steps = [{'t_s': 15.0 + 30.0 * i, 'yaw_deg': (40.0, -30.0, 60.0, 0.0, -50.0)[i % 5]}
             for i in range(9)]
    return {'duration_s': DURATION_S, 'controller': {'type': 'pid'}, 'heading_steps': steps}


def record(tmp: Path) -> Path:
    """The noisy 5-minute bag (a mission on the graph, about a minute of wall time)."""
    sys.path.insert(0, str(REPO / 'test'))
    from fit_helpers import noisy_copy

    scenario = tmp / 'steps.yaml'
    scenario.write_text(yaml.safe_dump(scenario_doc()))
    truth = tmp / 'truth.yaml'
    truth.write_text(yaml.safe_dump({'model': TRUTH}))
    env = dict(os.environ, ROS_LOG_DIR=str(tmp / 'roslog'), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
               FASTDDS_DEFAULT_PROFILES_FILE=str(REPO / 'config' / 'fastdds.xml'))
    done = subprocess.run([str(ROBOSALMON), 'mission', str(scenario), '--model', str(truth),
                           '--out', str(tmp / 'run'), '--domain-id', '91'], env=env,
                          capture_output=True, text=True, timeout=1200, check=False)
    if done.returncode != 0:
        raise SystemExit(f'the mission failed: {done.stderr[-2000:]}')
    return noisy_copy(tmp / 'run' / 'bag', tmp / 'noisy', 1)


def one_round(bag: Path, scenario: Path, tmp: Path) -> dict[str, float]:
    from robosalmon_ros.core.runner import run_scenario
    from robosalmon_ros.fit.estimate import FitProblem, fit, fit_parameters, prepare_segments
    from robosalmon_ros.fit.recording import load_recording
    from robosalmon_ros.fit.segments import auto_segments
    from robosalmon_ros.interface.config import load_scenario, scenario_from_mapping

    sim_scenario = load_scenario(scenario)
    started = time.perf_counter()
    run_scenario(sim_scenario)
    sim_s = time.perf_counter() - started

    base = scenario_from_mapping(None)
    rec = load_recording(bag)
    segments = [s for s in auto_segments(rec, 0, base.vehicle.max_servo_angle_rad) if s.used]
    params = fit_parameters(list(TRUTH), base.resolved)
    started = time.perf_counter()
    problem = FitProblem(prepare_segments([rec], segments), params, base.resolved,
                         base.thrust_model, base.dt_s)
    result = fit(problem)
    fit_s = time.perf_counter() - started
    started = time.perf_counter()
    problem.replays([p.initial for p in params])
    replay_s = time.perf_counter() - started

    def process(*words: str) -> float:
        started = time.perf_counter()
        done = subprocess.run([str(ROBOSALMON), *words], capture_output=True, text=True,
                              timeout=600, check=False)
        if done.returncode != 0:
            raise SystemExit(f'{words[0]} failed: {done.stderr[-2000:]}')
        return time.perf_counter() - started

    fit_process_s = process('fit', str(bag), '--out', str(tmp / 'fit'), '--overwrite')
    sim_process_s = process('sim', str(scenario), '--out', str(tmp / 'sim'), '--overwrite',
                            '--no-plot')
    values = {p.key: p.value for p in result.parameters}
    return {'sim_s': sim_s, 'fit_s': fit_s, 'replay_s': replay_s, 'evaluations':
            float(result.evaluations), 'segments': float(len(segments)),
            'fit_process_s': fit_process_s, 'sim_process_s': sim_process_s,
            'eta_t': values['eta_t'], 'k_d': values['k_d'],
            'tendon_bias_deg': values['tendon_bias_deg']}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        started = time.perf_counter()
        bag = record(tmp)
        print(f'recording: {DURATION_S:.0f} s mission on the graph, noisy copy '
              f'({time.perf_counter() - started:.0f} s to make)')
        scenario = tmp / 'sim.yaml'
        scenario.write_text(yaml.safe_dump({**scenario_doc(), 'model': TRUTH}))
        from robosalmon_ros.core.warmup import warm_up

        warm_up()  # the compiled kernels loaded before anything is timed
        rounds = [one_round(bag, scenario, tmp) for _ in range(args.rounds)]
    med = {key: statistics.median(r[key] for r in rounds) for key in rounds[0]}
    print(f'fit of eta_t, k_d, tendon_bias_deg: {med["segments"]:.0f} segments, '
          f'{med["evaluations"]:.0f} evaluations')
    print(f'  estimates        eta_t {med["eta_t"]:.4f} (true {TRUTH["eta_t"]}), k_d '
          f'{med["k_d"]:.3f} ({TRUTH["k_d"]}), tendon bias {med["tendon_bias_deg"]:.3f} deg '
          f'({TRUTH["tendon_bias_deg"]})')
    print(f'  fit in process   {med["fit_s"]:.2f} s;  one {DURATION_S:.0f} s simulation '
          f'{med["sim_s"] * 1000:.1f} ms;  ratio fit / simulation '
          f'{med["fit_s"] / med["sim_s"]:.0f}')
    print(f'  one replay of every segment {med["replay_s"] * 1000:.1f} ms: '
          f'{med["replay_s"] / med["sim_s"]:.2f} x the simulation')
    print(f'  processes        robosalmon fit {med["fit_process_s"]:.2f} s, robosalmon sim '
          f'--no-plot {med["sim_process_s"]:.2f} s: ratio '
          f'{med["fit_process_s"] / med["sim_process_s"]:.1f}')
    spread = [r['fit_s'] / r['sim_s'] for r in rounds]
    print(f'  (ratio fit / simulation per round: {", ".join(f"{v:.0f}" for v in spread)})')


if __name__ == '__main__':
    main()
