"""Running a study: its cases (or its searches' probes) on an executor, the results written as
they finish, then the tables, statistics, plots and report (README, "Studies").

Outputs in the study folder: results.csv, cases/<case_id>.yaml (each case's resolved
scenario: ``robosalmon sim`` on it gives that case's figures), thresholds.csv (a search),
summary.json, the plots and report.html; study.yaml is the study as run, which ``--resume``
checks the folder against.
"""

import csv
import math
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from robosalmon_ros.core.errors import RoboSalmonError, ScenarioError
from robosalmon_ros.interface.config import document_yaml, load_defaults, load_identified
from robosalmon_ros.interface.parameters import resolve_scenario
from robosalmon_ros.study.executors import (
    SCHEDULER_WAIT_S,
    DaskExecutor,
    Executor,
    LocalExecutor,
    SerialExecutor,
    Task,
    WorkerLostError,
)
from robosalmon_ros.study.results import (
    RESULTS_FILE,
    THRESHOLDS_FILE,
    ResultsFile,
    parse_field,
    result_columns,
    threshold_columns,
    write_table,
)
from robosalmon_ros.study.search import Bisection
from robosalmon_ros.study.spec import MAX_PROBES, Case, StudySpec, load_study

if TYPE_CHECKING:
    import pandas as pd

STUDY_FILE = 'study.yaml'
CASES_DIR = 'cases'
# what a study writes into its folder; --overwrite removes these and nothing else
STUDY_OUTPUTS = (RESULTS_FILE, THRESHOLDS_FILE, 'summary.json', STUDY_FILE, f'{CASES_DIR}/c*.yaml',
                 'metrics.png', 'heatmap.png', 'thresholds.png', 'report.html',
                 f'{RESULTS_FILE}.tmp')
POLL_S = 0.2  # how often a waiting study looks at its stop flag
SCHEDULER_ADDRESS = re.compile(r'^tcp://[^\s/:]+:([0-9]{1,5})$')
# local worker processes at most, per core: more only share the cores (16 on 2 cores used 2.7 GB
# and ran slower than 2)
MAX_WORKERS_PER_CORE = 4


class StudyError(RoboSalmonError):
    """The study cannot go on: a cluster that cannot be reached or went away (exit 1)."""


class StudyInputError(StudyError):
    """Bad input: a folder that holds another study, a malformed scheduler address (exit 2)."""


@dataclass
class Outcome:
    """What :func:`execute` did."""

    rows: dict[str, dict[str, str]]
    total: int  # cases (a grid) or searches (a search) in the study
    ran: int  # cases run now
    skipped: int  # cases found in results.csv (--resume)
    interrupted: bool
    searches: list[Bisection] = field(default_factory=list)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)))


def study_document(spec: StudySpec) -> dict[str, Any]:
    """The study as run (the base resolved to its mapping): what study.yaml holds."""
    doc: dict[str, Any] = {'name': spec.name, 'base': dict(spec.base),
                           'grid': {k: list(v) for k, v in spec.grid}}
    if spec.seeds is not None:
        doc['seeds'] = spec.seeds
    if spec.search is not None:
        s = spec.search
        doc['search'] = {'key': s.key, 'low': s.low, 'high': s.high, 'tolerance': s.tolerance,
                         'max_time_factor': s.max_time_factor}
    return doc


def max_workers() -> int:
    """The most local workers a study takes: MAX_WORKERS_PER_CORE per core."""
    return MAX_WORKERS_PER_CORE * default_workers()


def make_executor(workers: int | None, scheduler: str | None,
                  should_stop: Callable[[], bool] | None,
                  scheduler_wait_s: float = SCHEDULER_WAIT_S) -> Executor:
    if scheduler is not None:  # (an empty one too: it is no address, not 'run locally')
        if workers is not None:
            raise StudyInputError('--workers and --scheduler exclude each other: the '
                                  "scheduler's workers run the cases")
        address = SCHEDULER_ADDRESS.match(scheduler)
        if not address or not 1 <= int(address.group(1)) <= 65535:
            raise StudyInputError(f'--scheduler {scheduler!r}: give tcp://HOST:PORT '
                                  '(a port in 1..65535)')
        try:
            return DaskExecutor(scheduler, worker_wait_s=scheduler_wait_s,
                                should_stop=should_stop)
        except (OSError, TimeoutError, ValueError) as exc:
            raise StudyError(f'cannot reach the Dask scheduler {scheduler}: {exc}') from None
        except WorkerLostError as exc:
            raise StudyError(str(exc)) from None
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise StudyInputError(f'workers {workers!r}: an integer >= 1 (or None: one per core)')
    if workers is not None and workers > max_workers():
        raise StudyInputError(f'--workers {workers}: at most {max_workers()} '
                              f'({MAX_WORKERS_PER_CORE} per core; this machine has '
                              f'{default_workers()})')
    n = default_workers() if workers is None else workers
    if n <= 1:
        return SerialExecutor(should_stop)
    return LocalExecutor(n)


class _Cases:
    """Resolves cases to tasks and writes their scenario files."""

    def __init__(self, spec: StudySpec, out: Path | None) -> None:
        self.spec = spec
        self.defaults = load_defaults()
        self.identified = load_identified()
        self.cases_dir = None if out is None else out / CASES_DIR
        if self.cases_dir is not None:
            self.cases_dir.mkdir(parents=True, exist_ok=True)

    def task(self, case: Case) -> Task:
        resolved = resolve_scenario(self.spec.scenario_mapping(case), self.defaults)
        if self.cases_dir is not None:
            path = self.cases_dir / f'{case.case_id}.yaml'
            temporary = path.with_suffix('.tmp')
            temporary.write_text(document_yaml(resolved), encoding='utf-8')
            temporary.replace(path)
        return Task(case.case_id, resolved, self.identified)


def case_fields(spec: StudySpec, case: Case) -> dict[str, Any]:
    """The columns of a row that say which case it is."""
    fields: dict[str, Any] = dict(case.grid)
    if spec.search is not None:
        fields[spec.search.key] = case.search_value
        fields['probe'] = case.probe
    fields['seed'] = case.seed
    return fields


def execute(spec: StudySpec, out: Path | None, executor: Executor, resume: bool = False,
            should_stop: Callable[[], bool] | None = None,
            progress: bool = True) -> Outcome:
    """Run every case not yet in results.csv; each row is appended as its case finishes."""
    from tqdm import tqdm

    columns = result_columns(spec)
    results = ResultsFile(out / RESULTS_FILE if out else Path(os.devnull), columns)
    if out is not None:
        if resume and (out / RESULTS_FILE).is_file():
            check_resumable(spec, out, results)
        (out / STUDY_FILE).write_text(yaml.safe_dump(study_document(spec), sort_keys=False))
        results.start()
    cases = _Cases(spec, out)
    known = dict(results.rows)
    skipped = 0
    ran = 0
    stop = should_stop or (lambda: False)
    pending: dict[str, tuple[Case, Bisection | None]] = {}
    searches: list[Bisection] = []
    queue: list[Case] = []
    if spec.search is None:
        queue = spec.cases()
        total = len(queue)
        bar_total = total
    else:
        searches = [Bisection(spec.search, group, seed)
                    for group in range(len(spec.combinations())) for seed in spec.seed_values()]
        total = len(searches)
        width = spec.search.high - spec.search.low
        per_search = 2 + min(MAX_PROBES, max(0, math.ceil(math.log2(
            width / spec.search.tolerance))))
        bar_total = total * per_search
    bar = tqdm(total=bar_total, desc=spec.name, unit='case', disable=not progress,
               dynamic_ncols=True, leave=True)
    combos = spec.combinations()
    interrupted = False

    def take(row: Mapping[str, Any], case: Case, search: Bisection | None) -> None:
        if search is not None and case.search_value is not None:
            search.record(case.search_value, row)
        bar.update(1)

    def next_probe(search: Bisection) -> None:
        """Submit the search's next probe, or take it from results.csv when it is there."""
        nonlocal skipped
        while True:
            value = search.next_value()
            if value is None:
                return
            case = Case(spec.case_id(search.group, search.seed, search.probes), search.group,
                        combos[search.group], search.seed, search.probes, value)
            row = known.get(case.case_id)
            if row is None:
                submit(case, search)
                return
            if parse_field(row[spec.search.key]) != value:  # type: ignore[union-attr]
                raise StudyInputError(f'{results.path}: {case.case_id} probed another value: '
                                      'the study changed; give another --out, or --overwrite')
            skipped += 1
            take({k: parse_field(v) for k, v in row.items()}, case, search)

    def record(row: Mapping[str, Any]) -> Bisection | None:
        """Append a finished case's row; the search it belongs to, if any."""
        nonlocal ran
        case, owner = pending.pop(row['case_id'])
        full = {**case_fields(spec, case), **row}
        results.append(full)
        ran += 1
        take(full, case, owner)
        return owner

    def submit(case: Case, search: Bisection | None) -> None:
        pending[case.case_id] = (case, search)
        executor.submit(cases.task(case))

    window = executor.in_flight * max(1, executor.workers)
    waiting = [case for case in queue if case.case_id not in known]
    skipped += len(queue) - len(waiting)
    bar.update(len(queue) - len(waiting))
    waiting.reverse()
    keyboard = False
    try:
        for search in searches:
            next_probe(search)
        while pending or waiting:
            while waiting and len(pending) < window and not stop():
                submit(waiting.pop(), None)
            if stop():
                interrupted = True
                break
            for row in executor.finished(POLL_S):
                owner = record(row)
                if owner is not None:
                    next_probe(owner)
            if stop() and pending:
                interrupted = True
                break
    except KeyboardInterrupt:
        interrupted = keyboard = True
    except WorkerLostError as exc:
        for row in exc.rows:  # finished beside the case that could not be run
            record(row)
        raise StudyError(f'{exc}; the finished cases are kept (--resume goes on)') from None
    finally:
        bar.close()
        executor.close()
        if out is not None:
            results.write_sorted()
        results.close()
    if keyboard:  # (after the finished cases are written) Python's own way to say so
        raise KeyboardInterrupt
    return Outcome(results.rows, total, ran, skipped, interrupted, searches)


CASE_ID = re.compile(r'^c([0-9]+)(?:-s([0-9]+))?(?:-p([0-9]+))?$')


def check_resumable(spec: StudySpec, out: Path, results: ResultsFile) -> None:
    """Load the finished rows of ``out`` for --resume, or refuse a folder that does not hold
    this study (StudyInputError): study.yaml missing or different, other columns, a case id
    this study does not have."""
    study_path = out / STUDY_FILE
    hint = 'give another --out, or --overwrite'
    if not study_path.is_file():
        raise StudyInputError(f'{out} has {RESULTS_FILE} but no {STUDY_FILE}: cannot tell which '
                              f'study it holds; {hint}')
    try:
        held = yaml.safe_load(study_path.read_text())
    except (yaml.YAMLError, OSError, UnicodeDecodeError):
        held = None
    if held != study_document(spec):
        raise StudyInputError(f'{out} holds another study ({study_path} differs); {hint}')
    try:
        results.load()
    except (ValueError, csv.Error, UnicodeDecodeError) as exc:
        raise StudyInputError(f'{exc}; {hint}') from None
    groups = len(spec.combinations())
    seeds = set(spec.seed_values())
    for case_id in results.rows:
        match = CASE_ID.match(case_id)
        ok = match is not None and int(match.group(1)) < groups and (
            spec.seeds is None or (match.group(2) is not None and int(match.group(2)) in seeds))
        if ok and match is not None and spec.search is None:
            ok = match.group(3) is None and case_id == spec.case_id(
                int(match.group(1)), int(match.group(2) or next(iter(seeds))))
        if ok and match is not None and spec.search is not None:
            ok = match.group(3) is not None and int(match.group(3)) < MAX_PROBES
        if not ok:
            raise StudyInputError(f'{results.path}: case {case_id!r} is not one of this '
                                  f"study's; {hint}")


def threshold_rows(spec: StudySpec, searches: list[Bisection]) -> list[dict[str, Any]]:
    combos = spec.combinations()
    rows = []
    for search in searches:
        row: dict[str, Any] = dict(combos[search.group])
        if spec.seeds is not None:
            row['seed'] = search.seed
        row.update(threshold=search.threshold if search.done else math.nan,
                   low=search.low, high=search.high, probes=search.probes)
        rows.append(row)
    return rows


def run(study: Path | str | Mapping[str, Any] | StudySpec, out: Path | str | None = None,
        workers: int | None = None, scheduler: str | None = None, resume: bool = False,
        progress: bool = True, should_stop: Callable[[], bool] | None = None,
        overwrite: bool = False, scheduler_wait_s: float = SCHEDULER_WAIT_S) -> 'pd.DataFrame':
    """Run a study and return its results (a DataFrame, a row per case, sorted by case_id).

    Args:
        study: a study file, its mapping, or a parsed :class:`StudySpec`.
        out: the folder for the outputs (None: nothing is written).
        workers: local worker processes (None: one per core; 1: in this process).
        scheduler: a Dask scheduler address (``tcp://HOST:PORT``): its workers run the cases.
        scheduler_wait_s: how long a scheduler may have no worker before the study gives up.
        resume: skip the cases already in ``out``/results.csv.
        overwrite: replace the outputs of an earlier study in ``out`` (STUDY_OUTPUTS; nothing
            else there is touched). Without it or ``resume``, a folder holding them is refused.

    Raises:
        ScenarioError: a bad study key or value (naming it).
        StudyInputError: ``out`` holds another study (or, without resume or overwrite, any
            study's outputs); workers and a scheduler both given.
        StudyError: the scheduler cannot be reached.
    """
    import pandas as pd

    from robosalmon_ros.study.report import write_report

    spec = study if isinstance(study, StudySpec) else load_study(
        Path(study) if isinstance(study, str | Path) else study)
    folder = None if out is None else Path(out)
    earlier: list[Path] = []
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        if not resume:
            earlier = sorted(path for pattern in STUDY_OUTPUTS for path in folder.glob(pattern))
            if earlier and not overwrite:
                raise StudyInputError(f'{folder} holds the outputs of a study '
                                      f'({earlier[0].name}): pass resume=True to go on with it '
                                      'or overwrite=True to replace them')
    # the executor first: a refused or unreachable one leaves the earlier outputs in place
    executor = make_executor(workers, scheduler, should_stop, scheduler_wait_s)
    try:
        for path in earlier:
            path.unlink(missing_ok=True)
    except OSError:
        executor.close()
        raise
    outcome = execute(spec, folder, executor, resume, should_stop, progress)
    columns = result_columns(spec)
    frame = pd.DataFrame([{c: parse_field(r.get(c, '')) for c in columns}
                          for _, r in sorted(outcome.rows.items())], columns=columns)
    thresholds = threshold_rows(spec, outcome.searches) if spec.search is not None else []
    if folder is not None and not outcome.interrupted:
        if spec.search is not None:
            write_table(folder / THRESHOLDS_FILE, threshold_columns(spec), thresholds)
        write_report(spec, frame, thresholds, folder)
    frame.attrs['interrupted'] = outcome.interrupted
    frame.attrs['ran'] = outcome.ran
    frame.attrs['skipped'] = outcome.skipped
    frame.attrs['thresholds'] = thresholds
    return frame


__all__ = ['STUDY_OUTPUTS', 'ScenarioError', 'StudyError', 'StudyInputError', 'run']
