"""What a value may be: the type, unit, range or choices of one parameter or scenario key.

A :class:`Spec` checks a value as a user writes it (YAML, ``-p name:=value``, ``robosalmon
param``) and gives it back in its canonical Python type: an integer literal for a double is a
float, a list of integers for a double array a list of floats. Anything else raises
:class:`~robosalmon_ros.core.errors.ScenarioError` naming the key, the value and what is
allowed. Every check of the graph's parameters and of the scenario keys is made here, from the
tables in :mod:`robosalmon_ros.interface.parameters`.
"""

import array
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from robosalmon_ros.core.errors import ScenarioError

Kind = Literal['double', 'integer', 'bool', 'string', 'double_array', 'string_array', 'records']
NUMERIC = ('double', 'integer')
# a value printed in an error is cut to this many characters (a huge list stays one line)
SHOWN_CHARS = 80


def shown(value: Any) -> str:
    """``repr(value)``, cut to one short line."""
    try:
        text = repr(value)
    except RecursionError:
        text = '<nested too deeply>'
    return text if len(text) <= SHOWN_CHARS else text[:SHOWN_CHARS - 3] + '...'


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class Spec:
    """One value's type, unit, range or choices and description.

    ``low``/``high`` bound a number (or every item of a double array); ``low_open`` makes the
    lower bound exclusive. ``nullable`` admits None (a scenario's "no bound"), written as -1.0
    on the ROS side (:meth:`to_ros`). ``records`` are lists of mappings whose numeric fields
    have specs of their own (``fields``); ``length`` fixes the length of an array;
    ``max_items`` bounds a list.
    """

    kind: Kind
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    nullable: bool = False
    length: int | None = None
    max_items: int | None = None
    fields: tuple[tuple[str, 'Spec'], ...] = field(default=())

    # ---- checks --------------------------------------------------------------------------------
    def check(self, key: str, value: Any) -> Any:
        """``value`` in its canonical type; ScenarioError(key, reason) when it is not allowed."""
        if value is None and self.nullable:
            return None
        kind = self.kind
        if kind == 'double':
            return self._number(key, value, integer=False)
        if kind == 'integer':
            return self._number(key, value, integer=True)
        if kind == 'bool':
            if not isinstance(value, bool):
                raise self.error(key, value)
            return value
        if kind == 'string':
            if not isinstance(value, str):
                raise self.error(key, value)
            if self.choices and value not in self.choices:
                raise self.error(key, value)
            return value
        if kind == 'records':
            return self._records(key, value)
        return self._array(key, value)

    def error(self, key: str, value: Any, why: str = '') -> ScenarioError:
        """The error for a value that is not allowed: what it is, and what would be."""
        reason = why or f'expected {self.allowed()}'
        return ScenarioError(key, f'{shown(value)} is not allowed: {reason}')

    def _number(self, key: str, value: Any, integer: bool) -> float | int:
        if not _is_number(value) or (integer and not isinstance(value, int)):
            raise self.error(key, value)
        number: float | int = value
        if not integer:
            try:
                number = float(value)
            except OverflowError:  # an integer too large for a double
                raise self.error(key, value) from None
            if not math.isfinite(number):
                raise self.error(key, value, f'must be finite ({self.allowed()})')
        if not self.in_range(number):
            raise self.error(key, value, f'out of range {self.range_text()}')
        return number

    def in_range(self, value: float) -> bool:
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or value <= self.high

    def _array(self, key: str, value: Any) -> list[Any]:
        if not isinstance(value, list | tuple):
            raise self.error(key, value)
        if self.length is not None and len(value) != self.length:
            raise self.error(key, value, f'expected {self.allowed()}')
        if self.max_items is not None and len(value) > self.max_items:
            raise self.error(key, value, f'more than {self.max_items} items')
        item = self.item()
        return [item.check(f'{key}[{i}]', v) for i, v in enumerate(value)]

    def item(self) -> 'Spec':
        """The spec of one item of an array."""
        kind: Kind = 'double' if self.kind == 'double_array' else 'string'
        return Spec(kind, self.description, self.unit, self.low, self.high, self.low_open,
                    self.choices)

    def _records(self, key: str, value: Any) -> list[dict[str, Any]]:
        names = [name for name, _ in self.fields]
        if not isinstance(value, list):
            raise self.error(key, value)
        if self.max_items is not None and len(value) > self.max_items:
            raise self.error(key, value, f'more than {self.max_items} items')
        out = []
        for i, record in enumerate(value):
            item_key = f'{key}[{i}]'
            if not isinstance(record, Mapping):
                raise ScenarioError(item_key, f'expected a mapping with {", ".join(names)}')
            for name in record:
                if name not in names:
                    raise ScenarioError(f'{item_key}.{name}', 'unknown key')
            missing = [n for n in names if n not in record]
            if missing:
                raise ScenarioError(item_key, f'missing {", ".join(missing)}')
            out.append({n: s.check(f'{item_key}.{n}', record[n]) for n, s in self.fields})
        return out

    # ---- text ----------------------------------------------------------------------------------
    def range_text(self) -> str:
        """The range as ``[low, high]``, ``(low, high]``, ``>= low`` or '' (no bound)."""
        unit = f' {self.unit}' if self.unit else ''
        low, high = (None if v is None else (f'{int(v)}' if self.kind == 'integer' else f'{v:g}')
                     for v in (self.low, self.high))
        if low is not None and high is not None:
            return f'{"(" if self.low_open else "["}{low}, {high}]{unit}'
        if low is not None:
            return f'{">" if self.low_open else ">="} {low}{unit}'
        if high is not None:
            return f'<= {high}{unit}'
        return ''

    def allowed(self) -> str:
        """What is allowed, in words: 'a number in [0, 2] Hz', 'one of pid, smc', ..."""
        span = self.range_text()
        nullable = ' or null' if self.nullable else ''
        if self.kind == 'double':
            return f'a number{" in " + span if span else ""}{nullable}'
        if self.kind == 'integer':
            return f'an integer{" in " + span if span else ""}{nullable}'
        if self.kind == 'bool':
            return 'true or false'
        if self.kind == 'string':
            return f'one of {", ".join(self.choices)}' if self.choices else 'a string'
        if self.kind == 'records':
            return f'a list of {{{", ".join(n for n, _ in self.fields)}}}'
        count = f'{self.length} ' if self.length is not None else ''
        what = 'numbers' if self.kind == 'double_array' else 'strings'
        return f'a list of {count}{what}{" in " + span if span else ""}'

    # ---- the ROS side --------------------------------------------------------------------------
    def to_ros(self, value: Any) -> Any:
        """The value as a ROS parameter holds it (None of a nullable spec: -1.0)."""
        if value is None and self.nullable:
            return -1.0
        return value

    def from_ros(self, key: str, value: Any) -> Any:
        """A ROS parameter's value checked and in its canonical type (-1 of a nullable spec:
        None)."""
        if self.nullable and _is_number(value) and value == -1:
            return None
        if isinstance(value, array.array):
            value = list(value)
        elif value is None and self.kind in ('double_array', 'string_array'):
            value = []  # rclpy reads `-p name:=[]` as a value not set
        return self.check(key, value)


_NAME_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')
# rmw takes a topic or service name of at most 255 - 8 characters; the longest name a
# namespace takes in this graph is a node's parameter service (the longest node name is the
# HIL mission's), so a namespace leaves room for it
ROS_NAME_MAX_LENGTH = 255 - 8
LONGEST_NAME_IN_A_NAMESPACE = '/robosalmon_hil_mission/set_parameters_atomically'
MAX_NAMESPACE_LENGTH = ROS_NAME_MAX_LENGTH - len(LONGEST_NAME_IN_A_NAMESPACE)


def absolute_namespace(key: str, text: str) -> str:
    """A ROS namespace made absolute (``fish1`` -> ``/fish1``), as ROS tools do; '' is the root.

    Raises:
        ScenarioError: not a valid namespace (each token a letter or underscore, then letters,
            digits and underscores; no empty token).
    """
    if text in ('', '/'):
        return '/'
    body = text.removeprefix('/')
    tokens = body.split('/')
    if not all(_NAME_TOKEN.fullmatch(t) for t in tokens):
        raise ScenarioError(key, f'{shown(text)} is not a ROS namespace: tokens of letters, '
                            'digits and underscores, not starting with a digit, between "/"')
    if any(t.startswith('_') for t in tokens):
        # ROS hides such names: the graph's own checks and tools skip them, and it never ran
        raise ScenarioError(key, f'{shown(text)}: a token starting with "_" makes every topic '
                            'in it hidden to ROS tools; start each with a letter')
    if len(body) + 1 > MAX_NAMESPACE_LENGTH:
        raise ScenarioError(key, f'a namespace of {len(body) + 1} characters: at most '
                            f'{MAX_NAMESPACE_LENGTH} (ROS names are at most '
                            f"{ROS_NAME_MAX_LENGTH} characters, and the graph's longest, "
                            f'<namespace>{LONGEST_NAME_IN_A_NAMESPACE}, must fit)')
    return '/' + body


def absolute_topic(key: str, text: str) -> str:
    """A topic name made absolute as the commands take it (``robosalmon/odom`` is
    ``/robosalmon/odom``, as a namespace is).

    Raises:
        ScenarioError: empty, or not a ROS name (tokens as a namespace's), or too long.
    """
    if not text.strip('/'):
        raise ScenarioError(key, f'{shown(text)} names no topic')
    body = text.removeprefix('/')
    if not all(_NAME_TOKEN.fullmatch(t) for t in body.split('/')):
        raise ScenarioError(key, f'{shown(text)} is not a ROS topic name: tokens of letters, '
                            'digits and underscores, not starting with a digit, between "/"')
    if len(body) + 1 > ROS_NAME_MAX_LENGTH:
        raise ScenarioError(key, f'a topic name of {len(body) + 1} characters: at most '
                            f'{ROS_NAME_MAX_LENGTH}')
    return '/' + body
