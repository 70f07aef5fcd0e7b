"""Running a study: its cases (or its searches' probes) on an executor, the results written as
they finish, then the tables, statistics, plots and report (README, "Studies").

Outputs in the study folder: results.csv, cases/<case_id>.yaml (each case's resolved
scenario: ``robosalmon sim`` on it gives that case's figures), thresholds.csv (a search),
summary.json, the plots and report.html; study.yaml is the study as run, which ``--resume``
checks the folder against.
"""

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from robosalmon_ros.core.errors import ScenarioError
from robosalmon_ros.interface.config import load_defaults, load_identified
from robosalmon_ros.interface.parameters import resolve_scenario
from robosalmon_ros.study.executors import (
    DaskExecutor,
    Executor,
    LocalExecutor,
    SerialExecutor,
    Task,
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
from robosalmon_ros.study.spec import Case, StudySpec, load_study

if TYPE_CHECKING:
    import pandas as pd

STUDY_FILE = 'study.yaml'
CASES_DIR = 'cases'
# what a study writes into its folder; --overwrite removes these and nothing else
STUDY_OUTPUTS = (RESULTS_FILE, THRESHOLDS_FILE, 'summary.json', STUDY_FILE, CASES_DIR, '*.png',
                 'report.html', '*.tmp')
POLL_S = 0.2  # how often a waiting study looks at its stop flag


class StudyError(Exception):
    """The study cannot run: its folder holds another study, a cluster cannot be reached."""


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


def make_executor(workers: int | None, scheduler: str | None,
                  should_stop: Callable[[], bool] | None) -> Executor:
    if scheduler:
        try:
            return DaskExecutor(scheduler)
        except (OSError, TimeoutError, ValueError) as exc:
            raise StudyError(f'cannot reach the Dask scheduler {scheduler}: {exc}') from None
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
            temporary.write_text(yaml.safe_dump(resolved, sort_keys=False))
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
            study_path = out / STUDY_FILE
            if study_path.is_file() and yaml.safe_load(
                    study_path.read_text()) != study_document(spec):
                raise StudyError(f'{out} holds another study ({study_path} differs): give '
                                 'another --out, or --overwrite')
            try:
                results.load()
            except ValueError as exc:
                raise StudyError(str(exc)) from None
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
        per_search = 2 + max(0, math.ceil(math.log2(width / spec.search.tolerance)))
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
                raise StudyError(f'{results.path}: {case.case_id} probed another value: the '
                                 'study changed; give another --out, or --overwrite')
            skipped += 1
            take({k: parse_field(v) for k, v in row.items()}, case, search)

    def submit(case: Case, search: Bisection | None) -> None:
        pending[case.case_id] = (case, search)
        executor.submit(cases.task(case))

    try:
        if spec.search is None:
            for case in queue:
                if case.case_id in known:
                    skipped += 1
                    bar.update(1)
                else:
                    submit(case, None)
        else:
            for search in searches:
                next_probe(search)
        while pending:
            if stop():
                interrupted = True
                break
            for row in executor.finished(POLL_S):
                case, owner = pending.pop(row['case_id'])
                full = {**case_fields(spec, case), **row}
                results.append(full)
                ran += 1
                take(full, case, owner)
                if owner is not None:
                    next_probe(owner)
            if stop() and pending:
                interrupted = True
                break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        executor.close()
        if out is not None:
            results.write_sorted()
    return Outcome(results.rows, total, ran, skipped, interrupted, searches)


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
        progress: bool = True, should_stop: Callable[[], bool] | None = None
        ) -> 'pd.DataFrame':
    """Run a study and return its results (a DataFrame, a row per case, sorted by case_id).

    Args:
        study: a study file, its mapping, or a parsed :class:`StudySpec`.
        out: the folder for the outputs (None: nothing is written).
        workers: local worker processes (None: one per core; 1: in this process).
        scheduler: a Dask scheduler address (``tcp://HOST:PORT``): its workers run the cases.
        resume: skip the cases already in ``out``/results.csv.

    Raises:
        ScenarioError: a bad study key or value (naming it).
        StudyError: the folder holds another study; the scheduler cannot be reached.
    """
    import pandas as pd

    from robosalmon_ros.study.report import write_report

    spec = study if isinstance(study, StudySpec) else load_study(
        Path(study) if isinstance(study, str | Path) else study)
    folder = None if out is None else Path(out)
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    executor = make_executor(workers, scheduler, should_stop)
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


__all__ = ['STUDY_OUTPUTS', 'ScenarioError', 'StudyError', 'run']
