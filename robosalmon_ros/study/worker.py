"""One case of a study: a resolved scenario in, a row of results out. Every executor (in
process, local worker processes, Dask workers) calls :func:`run_case`, so a case's figures do
not depend on where it ran; and :func:`simulate` is the same run for a notebook.

A case carries everything it needs (its resolved scenario and the identified steering model
the SMC design uses), so a worker on another host reads no config file.
"""

import math
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import yaml

from robosalmon_ros.core.metrics import SUMMARY_SCALARS, summarize
from robosalmon_ros.core.runner import COLUMNS, RunResult, run_scenario
from robosalmon_ros.core.scenario import IdentifiedModel, parse_scenario

if TYPE_CHECKING:
    import pandas as pd

STATUSES = ('completed', 'timed_out', 'error')
ROW_TAIL = ('status', 'error', 'wall_s')  # the last columns of every row


def case_status(result: RunResult) -> str:
    """'completed' when the run reached its end (a waypoint mission: the mission completed),
    'timed_out' when a waypoint mission ran out of duration_s."""
    if result.scenario.waypoints and not result.mission_completed:
        return 'timed_out'
    return 'completed'


def run_case(case_id: str, resolved: Mapping[str, Any], identified: IdentifiedModel,
             should_stop: Callable[[], bool] | None = None) -> dict[str, Any] | None:
    """Run one case; its row: ``case_id``, every scalar of summary.json (None where not
    applicable), ``status``, ``error`` and ``wall_s``. Any error of the case is its row's
    ``error`` (status 'error'), never an exception. None when ``should_stop`` ended it."""
    started = time.perf_counter()
    row: dict[str, Any] = {'case_id': case_id}
    try:
        scenario = parse_scenario(resolved, identified)
        result = run_scenario(scenario, should_stop=should_stop)
        if result.end_reason == 'interrupted':
            return None
        summary = summarize(result)
        row.update({key: summary[key] for key in SUMMARY_SCALARS})
        row['status'], row['error'] = case_status(result), ''
    except Exception as exc:  # a case that raises is recorded, and the study goes on
        row.update(dict.fromkeys(SUMMARY_SCALARS))
        row['status'], row['error'] = 'error', f'{type(exc).__name__}: {exc}'
    row['wall_s'] = time.perf_counter() - started
    return row


def simulate(scenario: Mapping[str, Any] | None = None
             ) -> tuple['pd.DataFrame', dict[str, Any]]:
    """Run one scenario mapping (as a scenario file holds it; None: the defaults) on the pure
    core, as ``robosalmon sim`` does.

    Returns:
        The trajectory (a DataFrame of every output row, the columns of trajectory.csv, SI
        units, NED, angles in rad) and the summary (the figures of summary.json).

    Raises:
        ScenarioError: a bad key or value, naming the key.
    """
    import pandas as pd

    from robosalmon_ros.interface.config import scenario_from_mapping

    result = run_scenario(scenario_from_mapping(scenario))
    frame = pd.DataFrame(result.output_rows, columns=list(COLUMNS))
    return frame, summarize(result)


def format_value(value: Any) -> str:
    """A results field: floats with repr (exact), None and NaN empty, booleans lower case, a
    list or mapping (a grid value such as heading_steps) in YAML's flow style, as a study file
    writes it."""
    if value is None:
        return ''
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) or math.isinf(value) else ''
    if isinstance(value, list | tuple | dict):
        return str(yaml.safe_dump(value, default_flow_style=True, sort_keys=False,
                                  width=1_000_000)).strip()
    return str(value)
