"""A study's results.csv and thresholds.csv: columns, exact formatting, appending as cases
finish, and reading back for ``--resume``.

Every float is written with ``repr`` (read back exactly), None and NaN as an empty field, so
the file does not depend on the executor; only ``wall_s`` does. Rows are appended in the order
cases finish (a stopped study keeps each one) and sorted by ``case_id`` when the study ends.
"""

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import yaml

from robosalmon_ros.core.metrics import SUMMARY_SCALARS
from robosalmon_ros.study.spec import StudySpec
from robosalmon_ros.study.worker import ROW_TAIL, format_value

RESULTS_FILE = 'results.csv'
THRESHOLDS_FILE = 'thresholds.csv'


def result_columns(spec: StudySpec) -> list[str]:
    """case_id, the grid keys, (the searched key and the probe), seed, the summary scalars,
    status, error, wall_s."""
    columns = ['case_id', *spec.grid_keys]
    if spec.search is not None:
        columns += [spec.search.key, 'probe']
    return [*columns, 'seed', *SUMMARY_SCALARS, *ROW_TAIL]


def threshold_columns(spec: StudySpec) -> list[str]:
    seeded = ['seed'] if spec.seeds is not None else []
    return [*spec.grid_keys, *seeded, 'threshold', 'low', 'high', 'probes']


def format_row(row: Mapping[str, Any], columns: Sequence[str]) -> dict[str, str]:
    return {name: format_value(row.get(name)) for name in columns}


class ResultsFile:
    """results.csv, appended a row at a time (each flushed: a stopped study keeps it)."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = list(columns)
        self.rows: dict[str, dict[str, str]] = {}
        self._stream: TextIO | None = None  # open for appending while cases finish
        self._writer: csv.DictWriter[str] | None = None

    def load(self) -> None:
        """The rows already in the file (``--resume``); a header of other columns is a
        ValueError (the folder holds another study)."""
        with self.path.open(newline='', encoding='utf-8') as stream:
            reader = csv.DictReader(stream)
            if reader.fieldnames != self.columns:
                raise ValueError(f'{self.path} has other columns than this study')
            for row in reader:
                if None in row or any(v is None for v in row.values()):
                    continue  # a row cut short by a stop mid-write: the case runs again
                self.rows[row['case_id']] = row

    def start(self) -> None:
        """Rewrite the file with the rows it holds (a fresh header when it holds none)."""
        self.write_sorted()

    def append(self, row: Mapping[str, Any]) -> None:
        text = format_row(row, self.columns)
        self.rows[text['case_id']] = text
        if self._stream is None or self._writer is None:
            self._stream = self.path.open('a', newline='', encoding='utf-8')
            self._writer = csv.DictWriter(self._stream, self.columns, lineterminator='\n')
        self._writer.writerow(text)
        self._stream.flush()  # (each row on disk as its case ends: a stopped study keeps it)

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = self._writer = None

    def write_sorted(self) -> None:
        self.close()
        temporary = self.path.with_suffix('.csv.tmp')
        with temporary.open('w', newline='', encoding='utf-8') as stream:
            writer = csv.DictWriter(stream, self.columns, lineterminator='\n')
            writer.writeheader()
            for case_id in sorted(self.rows):
                writer.writerow(self.rows[case_id])
        temporary.replace(self.path)


def write_table(path: Path, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> None:
    with path.open('w', newline='', encoding='utf-8') as stream:
        writer = csv.DictWriter(stream, list(columns), lineterminator='\n')
        writer.writeheader()
        for row in rows:
            writer.writerow(format_row(row, columns))


def parse_field(text: str) -> Any:
    """A results field back as a value: '' -> None, true/false, int, float, a list or mapping
    (YAML flow style), else the text."""
    if text == '':
        return None
    if text in ('true', 'false'):
        return text == 'true'
    if text[0] in '[{':
        try:
            return yaml.safe_load(text)
        except yaml.YAMLError:
            return text
    for kind in (int, float):
        try:
            value = kind(text)
        except ValueError:
            continue
        return value if not (isinstance(value, float) and math.isnan(value)) else None
    return text
