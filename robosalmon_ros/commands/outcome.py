"""How a mission run ended, for `robosalmon mission` and `mission --hil` alike."""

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
