"""Benchmark of `robosalmon study`: parallel speed-up, per-case overhead, a Dask cluster.

Prints, measured in this run (the machine's speed drifts, so every figure has its baseline
from the same run):
* cases per second of a study of square missions in process (``--workers 1``) and on 2 local
  workers, and their ratio (target >= 1.7 on 2 cores);
* the per-case overhead: a case's wall time in the in-process study against the bare
  ``run_scenario`` of the same scenario, as a share of that simulation time (target <= 5 %);
* the same study on a Dask ``LocalCluster`` of 2 single-threaded worker processes against the
  in-process run (target >= 1.6);
* the wall time of the shipped maximum-current study (``config/studies/max_current.yaml``) on
  2 local workers (``--no-max-current`` leaves it out).

Run: .venv/bin/python bench/bench_study.py [--cases N] [--no-max-current]
"""

import argparse
import statistics
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SQUARE = [{'north_m': 10.0, 'east_m': 0.0}, {'north_m': 10.0, 'east_m': 10.0},
          {'north_m': 0.0, 'east_m': 10.0}, {'north_m': 0.0, 'east_m': 0.0}]


def square_study(cases: int) -> dict[str, object]:
    """`cases` square missions in a Gauss-Markov current, one per seed (about 210 s each)."""
    return {'name': 'bench', 'seeds': cases,
            'base': {'duration_s': 400.0, 'waypoints': SQUARE,
                     'current': {'model': 'gauss_markov', 'speed_m_s': 0.03, 'sigma': 0.002,
                                 'direction_deg': 90.0}}}


def timed_study(study: dict[str, object], tmp: Path, name: str, **kwargs: object) -> float:
    from robosalmon_ros.study import run

    started = time.perf_counter()
    frame = run(study, tmp / name, progress=False, **kwargs)  # type: ignore[arg-type]
    wall = time.perf_counter() - started
    assert set(frame['status']) == {'completed'}, frame['status'].value_counts()
    return wall


def bare_simulation_s(study: dict[str, object], seeds: int) -> tuple[float, float]:
    """(mean wall seconds of run_scenario alone, mean simulated seconds) over `seeds` seeds."""
    from robosalmon_ros.core.runner import run_scenario
    from robosalmon_ros.interface.config import scenario_from_mapping

    walls, sims = [], []
    for seed in range(1, seeds + 1):
        base = dict(study['base'])  # type: ignore[arg-type]
        base['current'] = {**base['current'], 'seed': seed}
        scenario = scenario_from_mapping(base)
        started = time.perf_counter()
        result = run_scenario(scenario)
        walls.append(time.perf_counter() - started)
        sims.append(float(result.log[-1, 0]))
    return statistics.mean(walls), statistics.mean(sims)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cases', type=int, default=16)
    parser.add_argument('--no-max-current', action='store_true')
    args = parser.parse_args()
    from robosalmon_ros.core.warmup import warm_up

    warm_up()
    study = square_study(args.cases)
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        bare_wall, sim_s = bare_simulation_s(study, min(args.cases, 6))
        serial = timed_study(study, tmp, 'serial', workers=1)
        local = timed_study(study, tmp, 'local', workers=2)
        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            timed_study(square_study(2), tmp, 'dask_warm', scheduler=cluster.scheduler_address)
            dask = timed_study(study, tmp, 'dask', scheduler=cluster.scheduler_address)
        per_case = serial / args.cases
        overhead = (per_case - bare_wall) / bare_wall
        print(f'== study of {args.cases} square missions (about {sim_s:.0f} s simulated each) ==')
        print(f'in process (--workers 1): {serial:6.2f} s, {args.cases / serial:5.2f} cases/s')
        print(f'2 local workers:          {local:6.2f} s, {args.cases / local:5.2f} cases/s, '
              f'ratio {serial / local:.2f} (target >= 1.7)')
        print(f'Dask LocalCluster, 2 workers: {dask:6.2f} s, ratio to in process '
              f'{serial / dask:.2f} (target >= 1.6)')
        print(f'per case: {per_case * 1e3:.1f} ms in the study against {bare_wall * 1e3:.1f} ms '
              f'of bare run_scenario: overhead {overhead * 100:.1f} % of the simulation time '
              f'(target <= 5 %)')
        if not args.no_max_current:
            from robosalmon_ros.study import run

            started = time.perf_counter()
            frame = run(REPO / 'config' / 'studies' / 'max_current.yaml', tmp / 'max_current',
                        workers=2, progress=False)
            wall = time.perf_counter() - started
            print(f'shipped max_current study: {len(frame)} cases in {wall:.1f} s on 2 local '
                  f'workers')


if __name__ == '__main__':
    main()
