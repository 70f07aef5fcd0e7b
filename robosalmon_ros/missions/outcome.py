"""How a mission run ended, for every kind of graph run."""

from dataclasses import dataclass, field

from robosalmon_ros.core.runner import RunResult


@dataclass(frozen=True)
class MissionOutcome:
    """The collected run, how it ended, and wall seconds per phase: ``startup_s`` (nodes up and
    matched), ``run_s`` (tick 0 to the last tick collected), ``shutdown_s``, ``collect_s``
    (decoding the recorded messages into rows)."""

    result: RunResult
    failure: str | None
    exit_codes: dict[str, int | None]
    timing_s: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


@dataclass
class WorldOutcome:
    """How a run of several fish ended: each vehicle's result and failure (None: its run
    reached its end), the node exit codes, notes and phase wall times; ``stopped_by``: per
    vehicle, the vehicles whose failure stopped it (end_reason 'stopped')."""

    results: list[RunResult]
    failures: list[str | None]
    failure: str | None
    exit_codes: dict[str, int | None]
    notes: list[str]
    timing_s: dict[str, float]
    stopped_by: list[list[str]] = field(default_factory=list)


def phase_times(marks: dict[str, float]) -> dict[str, float]:
    """Wall seconds of a run's phases, from the marks begin, start, end, stopped, collected (a
    run that never started: no start mark, its run phase is empty)."""
    start = marks.get('start', marks['end'])
    return {'startup_s': start - marks['begin'], 'run_s': marks['end'] - start,
            'shutdown_s': marks['stopped'] - marks['end'],
            'collect_s': marks['collected'] - marks['stopped']}
