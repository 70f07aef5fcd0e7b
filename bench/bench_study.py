"""Benchmark of `robosalmon study`: parallel speed-up, per-case overhead, a Dask cluster.

Prints, measured in this run (the machine's speed drifts, so every figure has its baseline
from the same run):
* cases per second of a study of square missions in process (``--workers 1``) and on 2 local
  workers, and their ratio (target >= 1.7 on 2 cores);
* the per-case overhead: a case's wall time in the in-process study against the bare
  ``run_scenario`` of the same cases (same seeds, each bare run just before its case), as a
  share of that simulation time (target <= 5 %);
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


def per_case_overhead(study: dict[str, object], tmp: Path) -> tuple[float, float]:
    """(seconds of the in-process study, seconds of bare run_scenario of the same cases): each
    case's bare run is made just before the study runs it (the machine's speed drifts by
    several per cent within seconds, so the two are measured side by side, case by case) and
    taken out of the study's time. The study's time leaves out the report, written once."""
    from robosalmon_ros.core.runner import run_scenario
    from robosalmon_ros.core.scenario import parse_scenario
    from robosalmon_ros.study.executors import SerialExecutor, Task
    from robosalmon_ros.study.run import execute
    from robosalmon_ros.study.spec import load_study

    class PairedExecutor(SerialExecutor):
        """The in-process executor; each task's bare run (parse untimed) goes first."""

        bare_s = 0.0  # the bare runs' time
        aside_s = 0.0  # everything this class adds, to take out of the study's time

        def submit(self, task: Task) -> None:
            started = time.perf_counter()
            scenario = parse_scenario(task.resolved, task.identified)
            bare_start = time.perf_counter()
            run_scenario(scenario)
            ended = time.perf_counter()
            self.bare_s += ended - bare_start
            self.aside_s += ended - started
            super().submit(task)

    executor = PairedExecutor()
    (tmp / 'paired').mkdir()
    started = time.perf_counter()
    execute(load_study(study), tmp / 'paired', executor, progress=False)
    return time.perf_counter() - started - executor.aside_s, executor.bare_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cases', type=int, default=480)
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--no-max-current', action='store_true')
    args = parser.parse_args()
    from distributed import LocalCluster

    from robosalmon_ros.core.warmup import warm_up

    warm_up()
    with tempfile.TemporaryDirectory() as folder:  # the report's imports (matplotlib, ...)
        timed_study(square_study(2), Path(folder), 'warm', workers=1)
    study = square_study(args.cases)
    print(f'== a study of {args.cases} square missions in a Gauss-Markov current, one per seed; '
          f'each round measures all, as the machine speed drifts ==')
    print('round  in process  2 workers (ratio)  Dask 2 workers (ratio)  per-case overhead  '
          'report')
    local_ratios, dask_ratios, overheads = [], [], []
    for i in range(args.rounds):
        with tempfile.TemporaryDirectory() as folder:
            tmp = Path(folder)
            cases_s, bare_s = per_case_overhead(study, tmp)
            serial = timed_study(study, tmp, 'serial', workers=1)
            local = timed_study(study, tmp, 'local', workers=2)
            # the cluster (its scheduler is a thread of this process) is up for its own run
            # only: idle, it still takes the GIL now and then from the runs above
            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster:
                timed_study(square_study(2), tmp, 'dask_warm',
                            scheduler=cluster.scheduler_address)
                dask = timed_study(study, tmp, 'dask', scheduler=cluster.scheduler_address)
        local_ratios.append(serial / local)
        dask_ratios.append(serial / dask)
        overheads.append((cases_s - bare_s) / bare_s)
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
