"""Benchmark of a closed-loop tick and of the whole `robosalmon sim` process (issue 15, item 7).

Prints, measured in this run (every ratio has its baseline from the same run):
* the cost of a closed-loop tick of the square mission (``run_scenario``: guidance, control,
  tail beat, current, the log row and the plant step) against the cost of its RK4 sub-steps
  alone (``kernel.rk4_tick`` with the same sub-steps, in a compiled loop's terms: one call a
  tick), and the ratio (target <= 3);
* the real-time factor of the loop alone (``run_scenario`` in a warm process) and of the whole
  ``robosalmon sim`` process (start to exit, with and without ``--no-plot``), and their ratio
  (target >= 0.5);
* where the process's time goes: its wall time, and the floor of any process that runs the
  loop (the interpreter, numpy and numba imported, the compiled kernels loaded from their
  cache: ``core.warmup`` in a fresh process), against the loop's own time.

Run: .venv/bin/python bench/bench_sim_process.py [--rounds R]
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SQUARE = REPO / 'config' / 'scenarios' / 'square_mission.yaml'


def loop_figures() -> tuple[float, float, float, int]:
    """(loop wall s, simulated s, RK4 wall s for the same ticks, ticks) of the square."""
    from robosalmon_ros.core import kernel
    from robosalmon_ros.core.plant import initial_state
    from robosalmon_ros.core.runner import run_scenario, scenario_plant_model
    from robosalmon_ros.interface.config import load_scenario

    scenario = load_scenario(SQUARE)
    model = scenario_plant_model(scenario)
    run_scenario(scenario, model=model)  # warm
    started = time.perf_counter()
    result = run_scenario(scenario, model=model)
    loop_s = time.perf_counter() - started
    ticks = len(result.log)
    x = initial_state(surge_m_s=0.19).x.copy()
    zero = np.zeros(3)
    n_sub = scenario.substeps
    h = scenario.tick_s / n_sub
    setpoints = result.column('servo_cmd_rad')
    kernel.rk4_tick(x, model.params, model.table, 0.0, 0.0, zero, h, n_sub)
    started = time.perf_counter()
    for i in range(ticks):
        kernel.rk4_tick(x, model.params, model.table, float(setpoints[i]), 0.0, zero, h, n_sub)
    rk4_s = time.perf_counter() - started
    return loop_s, float(result.log[-1, 0]), rk4_s, ticks


def process_s(*extra: str) -> float:
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        subprocess.run([str(REPO / '.venv' / 'bin' / 'robosalmon'), 'sim', str(SQUARE), '--out',
                        f'{out}/r', *extra], check=True, capture_output=True,
                       env={'MPLBACKEND': 'Agg', 'PATH': '/usr/bin:/bin'})
        return time.perf_counter() - started


def floor_s() -> float:
    """Wall time of a process that imports the kernels and loads them from the cache."""
    started = time.perf_counter()
    subprocess.run([sys.executable, '-c', 'from robosalmon_ros.core.warmup import warm_up; '
                    'warm_up()'], check=True, cwd=REPO)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=3)
    args = parser.parse_args()
    sys.path.insert(0, str(REPO))
    print('round  tick us  RK4 us  tick/RK4   loop RTF  process RTF (--no-plot / plot)  ratio'
          '   process s  floor s  loop s')
    ratios, tick_ratios = [], []
    for i in range(args.rounds):
        loop_s, sim_s, rk4_s, ticks = loop_figures()
        bare = process_s('--no-plot')
        plotted = process_s()
        loop_rtf = sim_s / loop_s
        tick_ratios.append(loop_s / rk4_s)
        ratios.append((sim_s / bare) / loop_rtf)
        print(f'{i + 1:5d}  {loop_s / ticks * 1e6:7.1f}  {rk4_s / ticks * 1e6:6.1f}  '
              f'{loop_s / rk4_s:8.1f}  {loop_rtf:8.0f}x  {sim_s / bare:8.0f}x / '
              f'{sim_s / plotted:4.0f}x                {ratios[-1]:5.2f}   '
              f'{bare:9.2f}  {floor_s():7.2f}  {loop_s:6.3f}')
    print(f'median: tick / RK4 sub-steps {statistics.median(tick_ratios):.1f} (target <= 3); '
          f'sim process RTF / loop RTF {statistics.median(ratios):.2f} with --no-plot '
          '(target >= 0.5)')


if __name__ == '__main__':
    main()
