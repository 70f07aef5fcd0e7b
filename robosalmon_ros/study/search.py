"""A threshold search by bisection: the largest value of the searched key at which a run still
succeeds, for one (grid combination, seed).

Probe 0 runs at ``low`` (the baseline: it must complete, and its mission time sets the time
limit), probe 1 at ``high`` (a success there ends the search at ``high``); then the bracket
[low, high] (low succeeded, high failed) is halved until it is narrower than ``tolerance``.
A probe succeeds when its run completed and, for a mission, its mission time is within
``max_time_factor`` times the baseline's. The threshold is the bracket's ``low``; NaN when the
baseline itself fails. Probe values depend only on earlier outcomes, so a resumed study asks
for the same probes again, under the same case ids.
"""

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from robosalmon_ros.study.spec import MAX_PROBES, Search


@dataclass
class Bisection:
    """The state of one search."""

    search: Search
    group: int
    seed: int
    low: float = field(init=False)
    high: float = field(init=False)
    baseline_time_s: float | None = None
    probes: int = 0
    threshold: float = math.nan
    done: bool = False

    def __post_init__(self) -> None:
        self.low, self.high = self.search.low, self.search.high

    def next_value(self) -> float | None:
        """The searched key's value of the next probe (None when the search is done)."""
        if self.done:
            return None
        if self.probes == 0:
            return self.search.low
        if self.probes == 1:
            return self.search.high
        return self.low + 0.5 * (self.high - self.low)

    def succeeded(self, row: Mapping[str, Any]) -> bool:
        if row.get('status') != 'completed':
            return False
        time_s = row.get('mission_time_s')
        if time_s is None or self.baseline_time_s is None:
            return True
        return float(time_s) <= self.search.max_time_factor * self.baseline_time_s

    def record(self, value: float, row: Mapping[str, Any]) -> None:
        """Take the outcome of the probe at ``value`` (its results row)."""
        ok = self.succeeded(row)
        first = self.probes == 0
        self.probes += 1
        if first:
            if not ok:  # the baseline fails: there is no threshold in [low, high]
                self.done = True
                return
            time_s = row.get('mission_time_s')
            self.baseline_time_s = None if time_s is None else float(time_s)
            self.threshold = value
            return
        if ok:
            self.low = value
            self.threshold = value
        else:
            self.high = value
        if ok and value == self.search.high:
            self.low = self.high = value
        if (self.high - self.low <= self.search.tolerance or self.low == self.high
                or self.probes >= MAX_PROBES):
            self.done = True
