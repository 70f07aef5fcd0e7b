"""A study file: a base scenario, a grid over its keys, Monte-Carlo seeds and an optional
threshold search; parsed and expanded into cases (README, "Studies").

::

    name: cross_current
    base: ../scenarios/square_mission.yaml   # or a scenario mapping
    base_model: ../fits/fit.yaml             # optional: a model file (robosalmon fit's)
    grid:                                    # cartesian product over dotted scenario keys
      controller.type: [pid, smc]
    seeds: 20                                # seed 1..N into every seed key (SEED_KEYS)
    search:                                  # a threshold per (grid combination, seed)
      key: current.speed_m_s
      low: 0.0
      high: 0.25
      tolerance: 0.005
      max_time_factor: 3.0

Every case is validated as a scenario is (the same keys, types and ranges): a bad key or value
raises :class:`~robosalmon_ros.core.errors.ScenarioError` naming the study part and the key.
"""

import copy
import itertools
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robosalmon_ros.core.errors import RoboSalmonError, ScenarioError
from robosalmon_ros.core.scenario import parse_scenario
from robosalmon_ros.interface.config import (
    load_defaults,
    load_identified,
    load_yaml,
    scenario_from_mapping,
    with_model_file,
)
from robosalmon_ros.interface.parameters import (
    GRAPH_ONLY,
    SCENARIO,
    SEED_KEYS,
    resolve_scenario,
)
from robosalmon_ros.interface.schema import shown

STUDY_KEYS = ('name', 'base', 'base_model', 'grid', 'seeds', 'search')
SEARCH_KEYS = ('key', 'low', 'high', 'tolerance', 'max_time_factor')
MAX_CASES = 1_000_000  # a grid larger than this is a typo (and its results.csv would not fit)
MAX_SEEDS = 100_000
MAX_PROBES = 60  # bisection steps of one search: (high - low) / 2**58 is below any tolerance
# a finer tolerance only probes the same float again
MIN_RELATIVE_TOLERANCE = 1e-12
# a grid of at most this many combinations is parsed whole before any case runs, so that a
# value wrong only beside another is exit 2; a larger one value by value, each with the base
# (a 10,000-combination grid was 10,001 scenario parses before its first case, deaf to signals)
WHOLE_GRID_CHECK = 256
MAX_TIME_FACTOR = 3.0  # a search's default: success is a mission within 3x its time at low
NAME_PATTERN = re.compile(r'^[A-Za-z0-9_.-]{1,80}$')


@dataclass(frozen=True)
class Search:
    """Bisection on ``key`` over [low, high] to ``tolerance``. A probe succeeds when the run
    completes (a mission: within ``max_time_factor`` times its time at ``low``)."""

    key: str
    low: float
    high: float
    tolerance: float
    max_time_factor: float = MAX_TIME_FACTOR


@dataclass(frozen=True)
class Case:
    """One run of a study: its id, the grid values, seed, and for a search its probe."""

    case_id: str
    group: int  # index of the grid combination
    grid: tuple[tuple[str, Any], ...]
    seed: int
    probe: int | None = None
    search_value: float | None = None


@dataclass(frozen=True)
class StudySpec:
    """A parsed study (see the module docstring)."""

    name: str
    base: Mapping[str, Any]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    seeds: int | None
    search: Search | None
    source: str  # the file, or '<mapping>'

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(key for key, _ in self.grid)

    @property
    def n_combinations(self) -> int:
        """How many combinations the grid has (1 without a grid)."""
        return math.prod(len(values) for _, values in self.grid)

    def combinations(self) -> list[tuple[tuple[str, Any], ...]]:
        """The grid's cartesian product, in file order (the last key varies fastest)."""
        keys = self.grid_keys
        return [tuple(zip(keys, values, strict=True))
                for values in itertools.product(*(v for _, v in self.grid))]

    def seed_values(self) -> list[int]:
        """1..seeds, or the base scenario's own seed when the study is not seeded."""
        if self.seeds is None:
            return [int(scenario_from_mapping(self.base).resolved['current']['seed'])]
        return list(range(1, self.seeds + 1))

    def case_id(self, group: int, seed: int, probe: int | None = None) -> str:
        """``c<group>[-s<seed>][-p<probe>]``, zero-padded so ids sort in study order."""
        n_groups = max(1, self.n_combinations)
        text = f'c{group:0{len(str(n_groups - 1))}d}'
        if self.seeds is not None:
            text += f'-s{seed:0{len(str(self.seeds))}d}'
        if probe is not None:
            text += f'-p{probe:02d}'
        return text

    def cases(self) -> list[Case]:
        """Every case of a grid study (a search's probes come from its bisection)."""
        if self.search is not None:
            raise ValueError('a search study has probes, not a fixed list of cases')
        return [Case(self.case_id(group, seed), group, combo, seed)
                for group, combo in enumerate(self.combinations())
                for seed in self.seed_values()]

    def scenario_mapping(self, case: Case) -> dict[str, Any]:
        """The case's scenario document: the base with the grid values, the seed and the
        searched value set."""
        doc = copy.deepcopy(dict(self.base))
        flat: dict[str, Any] = dict(case.grid)
        if self.seeds is not None:
            flat.update({key: case.seed for key in SEED_KEYS})
        if self.search is not None and case.search_value is not None:
            flat[self.search.key] = case.search_value
        for key, value in flat.items():
            _set_dotted(doc, key, value)
        return doc


def message(exc: ScenarioError) -> str:
    """The error's text without its key."""
    text = str(exc)
    return text[len(exc.key) + 2:] if exc.key and text.startswith(f'{exc.key}: ') else text


def _set_dotted(doc: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split('.')
    target = doc
    for part in parts[:-1]:
        child = target.get(part)
        if not isinstance(child, dict):
            child = {}
            target[part] = child
        target = child
    target[parts[-1]] = copy.deepcopy(value)


class StudyStoppedError(RoboSalmonError):
    """``should_stop`` said so while the study was being checked."""


def load_study(source: Path | Mapping[str, Any],
               should_stop: Callable[[], bool] = lambda: False) -> StudySpec:
    """Parse and validate a study file (or its mapping). A relative ``base`` or
    ``base_model`` path is taken from the study file's folder (from the working folder for a
    mapping). ``base_model``'s model keys overlay the base's (a grid key still wins).
    ``should_stop`` is asked between the grid values it checks.

    Raises:
        ScenarioError: naming the study key, or the scenario key a case would set badly.
        StudyStoppedError: ``should_stop`` returned True.
    """
    if isinstance(source, Path):
        if not source.is_file():
            raise ScenarioError('', f'{source}: no such file')
        data = load_yaml(source)
        origin, folder = str(source), source.parent
    else:
        data, origin, folder = source, '<mapping>', Path('.')
    if not isinstance(data, Mapping):
        raise ScenarioError('', f'{origin}: a study must be a mapping')
    unknown = [str(k) for k in data if k not in STUDY_KEYS]
    if unknown:
        raise ScenarioError(unknown[0], f'unknown study key (one of {", ".join(STUDY_KEYS)})')
    default_name = Path(origin).stem if isinstance(source, Path) else 'study'
    name = data.get('name', default_name)
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise ScenarioError('name', f'{shown(name)}: 1-80 letters, digits, _ . -')
    base = _base(data.get('base'), folder)
    if data.get('base_model') is not None:
        base = _with_model(base, data['base_model'], folder)
    grid = _grid(data.get('grid'))
    seeds = data.get('seeds')
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int)
                              or not 1 <= seeds <= MAX_SEEDS):
        raise ScenarioError('seeds', f'{shown(seeds)}: an integer 1..{MAX_SEEDS}')
    search = _search(data.get('search'), grid)
    spec = StudySpec(name=name, base=base, grid=grid, seeds=seeds, search=search, source=origin)
    n_cases = spec.n_combinations * (seeds or 1)
    if n_cases > MAX_CASES:
        raise ScenarioError('grid', f'{n_cases} cases: more than {MAX_CASES}')
    _validate(spec, should_stop)
    return spec


def _base(value: Any, folder: Path) -> dict[str, Any]:
    if value is None:
        return {}
    if isinstance(value, str):
        path = folder / value  # (an absolute path stays itself)
        data = load_yaml(path) if path.is_file() else None
        if not path.is_file():
            raise ScenarioError('base', f'{path}: no such file')
        if data is None:
            return {}
        if not isinstance(data, dict):
            raise ScenarioError('base', f'{path}: the top level must be a mapping')
        return data
    if isinstance(value, Mapping):
        return copy.deepcopy(dict(value))
    raise ScenarioError('base', f'{shown(value)}: a scenario mapping or a scenario file path')


def _with_model(base: dict[str, Any], value: Any, folder: Path) -> dict[str, Any]:
    if not isinstance(value, str) or not value:
        raise ScenarioError('base_model', f'{shown(value)}: a model file path')
    try:
        return dict(with_model_file(base, folder / value))  # (an absolute path stays itself)
    except ScenarioError as exc:
        raise ScenarioError('base_model', str(exc)) from None


def _grid(value: Any) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    if value is None:
        return ()
    if not isinstance(value, Mapping):
        raise ScenarioError('grid', 'a mapping of dotted scenario keys to lists of values')
    grid = []
    for key, values in value.items():
        if not isinstance(key, str) or key not in SCENARIO:
            raise ScenarioError(f'grid.{key}', 'not a scenario key')
        if key in SEED_KEYS:
            raise ScenarioError(f'grid.{key}', 'a seed key: give `seeds: N` instead')
        if key in GRAPH_ONLY:
            raise ScenarioError(f'grid.{key}', 'a key of the graph only: it cannot change a '
                                'case (the cases run as robosalmon sim runs)')
        if not isinstance(values, Sequence) or isinstance(values, str) or not values:
            raise ScenarioError(f'grid.{key}', 'a non-empty list of values')
        for item in values:
            SCENARIO[key].check(f'grid.{key}', item)
        if len({_same(v) for v in values}) != len(values):
            raise ScenarioError(f'grid.{key}', 'a value is given twice')
        grid.append((key, tuple(values)))
    return tuple(grid)


def _search(value: Any, grid: tuple[tuple[str, tuple[Any, ...]], ...]) -> Search | None:
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise ScenarioError('search', f'a mapping with {", ".join(SEARCH_KEYS)}')
    unknown = [str(k) for k in value if k not in SEARCH_KEYS]
    if unknown:
        raise ScenarioError(f'search.{unknown[0]}', 'unknown key')
    missing = [k for k in SEARCH_KEYS[:4] if k not in value]
    if missing:
        raise ScenarioError(f'search.{missing[0]}', 'missing')
    key = value['key']
    if not isinstance(key, str) or key not in SCENARIO or SCENARIO[key].kind != 'double':
        raise ScenarioError('search.key', f'{shown(key)}: a numeric scenario key')
    if key in dict(grid):
        raise ScenarioError('search.key', f'{key} is also a grid key')
    numbers: dict[str, float] = {}
    for name in SEARCH_KEYS[1:]:
        item = value.get(name, MAX_TIME_FACTOR)
        if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(item):
            raise ScenarioError(f'search.{name}', f'{shown(item)}: a finite number')
        numbers[name] = float(item)
    for name in ('low', 'high'):
        SCENARIO[key].check(f'search.{name} ({key})', numbers[name])
    if not numbers['low'] < numbers['high']:
        raise ScenarioError('search.high', 'must be above search.low')
    width = numbers['high'] - numbers['low']
    if not width * MIN_RELATIVE_TOLERANCE <= numbers['tolerance'] < width:
        raise ScenarioError('search.tolerance', f'must be below high - low and at least '
                            f'{MIN_RELATIVE_TOLERANCE:g} of it')
    if numbers['max_time_factor'] < 1.0:
        raise ScenarioError('search.max_time_factor', 'must be >= 1')
    return Search(key, numbers['low'], numbers['high'], numbers['tolerance'],
                  numbers['max_time_factor'])


def _same(value: Any) -> str:
    """What a grid value is to a case: 1 and 1.0 are one value."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return shown(float(value))
    return shown(value)


def _validate(spec: StudySpec, should_stop: Callable[[], bool]) -> None:
    """The base, then every grid combination (at the search's ends) parses as a scenario: all
    of them in a grid of at most WHOLE_GRID_CHECK, each grid value beside the base in a larger
    one (a combination wrong only as a whole is then its case's error row)."""
    defaults, identified = load_defaults(), load_identified()  # once: a grid may be large
    try:
        parse_scenario(resolve_scenario(spec.base, defaults), identified)
    except ScenarioError as exc:
        raise ScenarioError(f'base.{exc.key}' if exc.key else 'base', message(exc)) from None
    ends: Sequence[float | None] = (None,) if spec.search is None else (
        spec.search.low, spec.search.high)
    seed = spec.seed_values()[0]
    combinations: Sequence[tuple[tuple[str, Any], ...]] = (
        spec.combinations() if spec.n_combinations <= WHOLE_GRID_CHECK else
        [((key, value),) for key, values in spec.grid for value in values])
    for group, combo in enumerate(combinations):
        for value in ends:
            if should_stop():
                raise StudyStoppedError('stopped while the grid was checked')
            case = Case('', group, combo, seed, None, value)
            try:
                parse_scenario(resolve_scenario(spec.scenario_mapping(case), defaults),
                               identified)
            except ScenarioError as exc:
                where = ', '.join(f'{k}={shown(v)}' for k, v in combo) or 'the base'
                raise ScenarioError(exc.key, f'{message(exc)} (grid combination {where})'
                                    ) from None
