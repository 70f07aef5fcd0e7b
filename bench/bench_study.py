"""Benchmark of `robosalmon study`: parallel speed-up, per-case overhead, a Dask cluster.

Prints, measured in this run (the machine's speed drifts, so every figure has its baseline
from the same run):
* cases per second of a study of square missions in process (``--workers 1``) and on 2 local
  workers, and their ratio (target >= 1.7 on 2 cores);
* the per-case overhead: a case's wall time in the in-process study against the bare
  ``run_scenario`` of the same cases (same seeds), as a share of that simulation time
  (target <= 5 %);
* the same study on a Dask ``LocalCluster`` of 2 single-threaded worker processes against the
  in-process run (target >= 1.6);
* the wall time of the shipped maximum-current study (``config/studies/max_current.yaml``) on
  2 local workers (``--no-max-current`` leaves it out).

The "in process" wall time includes the report (statistics, plots, report.html), written once
a study; the per-case overhead leaves it out. Each round measures everything once; the medians
of the rounds are the figures.

Run: .venv/bin/python bench/bench_study.py [--cases N] [--rounds R] [--no-max-current]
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


def cases_only_s(study: dict[str, object], tmp: Path) -> float:
    """Wall seconds of the in-process study's cases alone (what a case costs, without the
    report written once at the end)."""
    from robosalmon_ros.study.executors import SerialExecutor
    from robosalmon_ros.study.run import execute
    from robosalmon_ros.study.spec import load_study

    spec = load_study(study)
    (tmp / 'cases_only').mkdir()
    started = time.perf_counter()
    execute(spec, tmp / 'cases_only', SerialExecutor(), progress=False)
    return time.perf_counter() - started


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
    parser.add_argument('--cases', type=int, default=480)
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--no-max-current', action='store_true')
    args = parser.parse_args()
    from distributed import LocalCluster

    from robosalmon_ros.core.warmup import warm_up

    warm_up()
    study = square_study(args.cases)
    print(f'== a study of {args.cases} square missions in a Gauss-Markov current, one per seed; '
          f'each round measures all, as the machine speed drifts ==')
    print('round  in process  2 workers (ratio)  Dask 2 workers (ratio)  per-case overhead  '
          'report')
    local_ratios, dask_ratios, overheads = [], [], []
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        for i in range(args.rounds):
            with tempfile.TemporaryDirectory() as folder:
                tmp = Path(folder)
                timed_study(square_study(2), tmp, 'dask_warm',
                            scheduler=cluster.scheduler_address)
                bare_wall, _ = bare_simulation_s(study, args.cases)
                cases_s = cases_only_s(study, tmp)
                serial = timed_study(study, tmp, 'serial', workers=1)
                local = timed_study(study, tmp, 'local', workers=2)
                dask = timed_study(study, tmp, 'dask', scheduler=cluster.scheduler_address)
            local_ratios.append(serial / local)
            dask_ratios.append(serial / dask)
            overheads.append((cases_s / args.cases - bare_wall) / bare_wall)
            print(f'{i + 1:5d}  {serial:8.2f} s  {local:6.2f} s ({serial / local:4.2f})    '
                  f'{dask:6.2f} s ({serial / dask:4.2f})         {overheads[-1] * 100:6.1f} %'
                  f'        {serial - cases_s:4.2f} s')
    print(f'median: 2 local workers / in process {statistics.median(local_ratios):.2f} '
          f'(target >= 1.7); Dask LocalCluster of 2 / in process '
          f'{statistics.median(dask_ratios):.2f} (target >= 1.6); per-case overhead '
          f'{statistics.median(overheads) * 100:.1f} % of the simulation time (target <= 5 %; '
          'a case in the study against bare run_scenario of the same seeds)')
    if not args.no_max_current:
        from robosalmon_ros.study import run

        with tempfile.TemporaryDirectory() as folder:
            started = time.perf_counter()
            frame = run(REPO / 'config' / 'studies' / 'max_current.yaml', Path(folder),
                        workers=2, progress=False)
            wall = time.perf_counter() - started
        print(f'shipped max_current study: {len(frame)} cases in {wall:.1f} s on 2 local '
              'workers')


if __name__ == '__main__':
    main()
