"""Locating and loading the shipped configuration (defaults, identified model, scenarios).

The config directory is looked up, in order: ``$ROBOSALMON_CONFIG_DIR``; ``config/`` of the
source checkout this package runs from; ``share/robosalmon_ros/config`` under the interpreter's
prefix or any prefix on ``AMENT_PREFIX_PATH`` (a colcon or pip install).
"""

import json
import math
import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from robosalmon_ros.core.errors import RoboSalmonError, ScenarioError
from robosalmon_ros.core.scenario import IdentifiedModel, Scenario, World, parse_scenario
from robosalmon_ros.interface.parameters import (
    MAX_VEHICLES,
    VEHICLE_KEYS,
    VEHICLES_KEY,
    resolve_scenario,
)
from robosalmon_ros.interface.schema import absolute_namespace

if TYPE_CHECKING:
    from robosalmon_ros.board.servo_calibration import ServoCalibration

DEFAULTS_FILE = 'defaults.yaml'
IDENTIFIED_FILE = 'identified_model.yaml'
CALIBRATION_FILE = 'servo_calibration.yaml'


def config_dir() -> Path:
    """The directory holding defaults.yaml (see the module docstring for the search order)."""
    candidates: list[Path] = []
    env = os.environ.get('ROBOSALMON_CONFIG_DIR')
    if env:
        candidates.append(Path(env))
    candidates.append(Path(__file__).resolve().parents[2] / 'config')
    prefixes = [sys.prefix, *os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)]
    candidates.extend(Path(p) / 'share' / 'robosalmon_ros' / 'config' for p in prefixes if p)
    for path in candidates:
        if (path / DEFAULTS_FILE).is_file():
            return path
    raise FileNotFoundError(
        f'cannot find {DEFAULTS_FILE}; looked in ' + ', '.join(str(c) for c in candidates)
    )


class DuplicateKeyError(RoboSalmonError, yaml.YAMLError):
    """A mapping gives the same key twice (PyYAML would keep the last one silently)."""

    def __init__(self, key: str, where: str) -> None:
        super().__init__(f'{key}: given twice ({where})')
        self.key = key
        self.where = where


class UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, with a key given twice in one mapping an error."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: the base class says so
                break
            if duplicate:
                mark = key_node.start_mark
                raise DuplicateKeyError(str(key), f'line {mark.line + 1}')
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


# a float as YAML 1.2 (and ros2 param) write it: PyYAML reads YAML 1.1, whose floats need a dot,
# so 6e1, 1e-1 and 1E9 were strings ('expected a number'). Tried after YAML 1.1's own resolvers
# (an int stays an int, a date a date)
YAML12_FLOAT = re.compile(r'^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)[eE][-+]?[0-9]+$')
UniqueKeyLoader.add_implicit_resolver('tag:yaml.org,2002:float', YAML12_FLOAT,
                                      list('-+0123456789.'))


def parse_yaml(text: str) -> Any:
    """YAML text as the files are read (keys once, YAML 1.2 floats); yaml.YAMLError when it is
    not YAML."""
    return yaml.load(text, Loader=UniqueKeyLoader)


def load_yaml(path: Path) -> Any:
    """Parse a YAML file; a file that cannot be read or is not YAML (a syntax error, bytes that
    are not UTF-8, nesting too deep to parse) becomes a ScenarioError naming the file."""
    try:
        with path.open(encoding='utf-8') as stream:
            return yaml.load(stream, Loader=UniqueKeyLoader)
    except DuplicateKeyError as exc:
        raise ScenarioError(exc.key, f'{path}: given twice ({exc.where})') from None
    except yaml.YAMLError as exc:
        raise ScenarioError('', f'{path}: not valid YAML: {exc}') from None
    except UnicodeDecodeError as exc:
        raise ScenarioError('', f'{path}: not UTF-8 text (byte {exc.start})') from None
    except RecursionError:
        raise ScenarioError('', f'{path}: nested too deeply') from None
    except OSError as exc:
        raise ScenarioError('', f'{path}: {exc.strerror or exc}') from None


# a string written bare: a name that YAML 1.1 reads back as the same string
PLAIN_STRING = re.compile(r'[A-Za-z_][A-Za-z0-9_./-]*')
YAML_WORDS = frozenset({'y', 'n', 'yes', 'no', 'on', 'off', 'true', 'false', 'null'})
PRINTABLE_ASCII = re.compile(r'[ -~]*')  # a JSON string of these is a YAML double-quoted one
MAX_KEY_CHARS = 1024  # PyYAML's longest simple key


class _NotPlainDataError(RoboSalmonError):
    """A value :func:`document_yaml` leaves to PyYAML."""


def document_yaml(doc: dict[str, Any]) -> str:
    """A scenario document as block YAML that ``yaml.safe_load`` reads back equal, floats exact
    (written as PyYAML's SafeDumper writes them, from repr). A study writes one for every case:
    PyYAML's representer costs about 1.4 ms a scenario, this a tenth of it. It writes
    str-keyed mappings, lists and scalars of exactly str (names, or printable ASCII), bool,
    int, float and None; a document with anything else is yaml.safe_dump's."""
    try:
        return '\n'.join(_mapping_lines(doc, '')) + '\n' if doc else '{}\n'
    except _NotPlainDataError:
        return str(yaml.safe_dump(doc, sort_keys=False))


def _is_plain(text: str) -> bool:
    return bool(PLAIN_STRING.fullmatch(text)) and text.lower() not in YAML_WORDS


def _scalar(value: Any) -> str:
    kind = type(value)  # exactly: a subclass (numpy's float64) may print as something else
    if value is None:
        return 'null'
    if kind is bool:
        return 'true' if value else 'false'
    if kind is int:
        return str(value)
    if kind is float:
        if math.isnan(value):
            return '.nan'
        if math.isinf(value):
            return '.inf' if value > 0 else '-.inf'
        text = repr(value).lower()
        # YAML 1.1 reads 1e-05 as a string: PyYAML's representer writes 1.0e-05
        return text.replace('e', '.0e', 1) if '.' not in text and 'e' in text else text
    if kind is str:
        if _is_plain(value):
            return str(value)
        if PRINTABLE_ASCII.fullmatch(value):
            return json.dumps(value)
    raise _NotPlainDataError


def _mapping_lines(doc: dict[Any, Any], indent: str) -> list[str]:
    lines = []
    for key, value in doc.items():
        if type(key) is not str or not _is_plain(key) or len(key) > MAX_KEY_CHARS:
            raise _NotPlainDataError
        lines.extend(_entry_lines(f'{indent}{key}:', value, indent + '  ', indent))
    return lines


def _entry_lines(head: str, value: Any, indent: str, item_indent: str) -> list[str]:
    """The lines of ``head`` (``key:`` or ``-``) followed by ``value``."""
    if isinstance(value, dict) and value:
        return [head, *_mapping_lines(value, indent)]
    if isinstance(value, list) and value and any(isinstance(v, dict | list) for v in value):
        lines = [head]
        for item in value:
            inner = item_indent + '  '
            if isinstance(item, dict) and item:  # its first key on the dash's line
                first, *rest = _mapping_lines(item, inner)
                lines += [f'{item_indent}- {first[len(inner):]}', *rest]
            else:
                lines += _entry_lines(f'{item_indent}-', item, inner, inner)
        return lines
    if isinstance(value, dict):
        return [f'{head} {{}}']
    if isinstance(value, list):
        return [f'{head} [{", ".join(_scalar(v) for v in value)}]']
    return [f'{head} {_scalar(value)}']


def load_defaults() -> dict[str, Any]:
    """Every default: config/defaults.yaml, with the PID gains (``controller.pid``) from
    config/identified_model.yaml's ``pid_design``, their one home."""
    return load_defaults_from(config_dir())


def load_defaults_from(config: Path) -> dict[str, Any]:
    """:func:`load_defaults` of the config folder ``config``."""
    data = load_yaml(config / DEFAULTS_FILE)
    if not isinstance(data, dict) or not isinstance(data.get('controller'), dict):
        raise ScenarioError('', f'{DEFAULTS_FILE} must hold a mapping with a controller section')
    design = load_yaml(config / IDENTIFIED_FILE)
    try:
        gains = {name: design['pid_design'][name] for name in ('kp', 'ki', 'kd')}
    except (KeyError, TypeError):
        raise ScenarioError(f'{IDENTIFIED_FILE}: pid_design', 'needs kp, ki and kd') from None
    data['controller'] = {**data['controller'], 'pid': gains}
    return data


def identified_from_mapping(data: Any) -> IdentifiedModel:
    """Build an IdentifiedModel from its YAML form (see config/identified_model.yaml)."""
    try:
        rows = [[float(v) for v in row] for row in data['a_matrix']]
        b = [float(v) for v in data['b_vector']]
        e = [float(v) for v in data['e_vector']]
        if len(rows) != 3 or any(len(row) != 3 for row in rows) or len(b) != 3 or len(e) != 3:
            raise ValueError('A must be 3x3, b and e 3-vectors')
        a = tuple((row[0], row[1], row[2]) for row in rows)
        return IdentifiedModel(
            nomoto_k=float(data['nomoto_k']), nomoto_t=float(data['nomoto_t_s']),
            a_matrix=a, b_vector=(b[0], b[1], b[2]), speed_m_s=float(data['speed_m_s']),
            e_vector=(e[0], e[1], e[2]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ScenarioError(IDENTIFIED_FILE, f'malformed: {exc}') from None


def load_identified() -> IdentifiedModel:
    """config/identified_model.yaml."""
    return identified_from_mapping(load_yaml(config_dir() / IDENTIFIED_FILE))


def scenario_from_mapping(data: Any) -> Scenario:
    """A scenario document (the YAML as plain data; None: the defaults alone) checked against
    the schema, merged over the defaults and parsed."""
    return parse_scenario(resolve_scenario(data, load_defaults()), load_identified())


# what a model file holds: a model section in the scenario schema (robosalmon fit), maybe the
# servo's fitted gains (servo:), a controller section designed on it (robosalmon identify
# --model), and how each was made (fit:, identify:), which is not read here
MODEL_FILE_KEYS = ('model', 'servo', 'controller', 'fit', 'identify')
OVERLAY_SECTIONS = ('model', 'servo', 'controller')


def load_model_overlay(path: Path) -> dict[str, Any]:
    """The sections a model file (``--model FILE``) overlays: ``model`` (a mapping, always
    there), ``servo`` and ``controller`` (when the file has them), each checked key by key as a
    scenario's sections are.

    Raises:
        ScenarioError: no such file, not YAML, no model mapping, another top-level key, or a
            key or value the schema refuses (the message names the file and the key).
    """
    if not path.is_file():
        raise ScenarioError('', f'{path}: no such file')
    data = load_yaml(path)
    if not isinstance(data, dict) or not isinstance(data.get('model'), dict):
        raise ScenarioError('', f"{path}: a model file holds a 'model:' mapping (the "
                            "scenario's model section)")
    extra = sorted(str(key) for key in data if key not in MODEL_FILE_KEYS)
    if extra:
        raise ScenarioError('', f'{path}: {extra[0]}: a model file holds '
                            f'{", ".join(k + ":" for k in MODEL_FILE_KEYS)} only')
    overlay = {key: data[key] for key in OVERLAY_SECTIONS if key in data}
    for section in OVERLAY_SECTIONS[1:]:
        if not isinstance(overlay.get(section, {}), dict):
            raise ScenarioError('', f'{path}: {section}: expected a mapping')
    try:  # key by key, and across keys (a steering model given whole or not at all)
        parse_scenario(resolve_scenario(overlay, load_defaults()), load_identified())
    except ScenarioError as exc:
        raise ScenarioError('', f'{path}: {exc}') from None
    return {key: dict(value) for key, value in overlay.items()}


def _overlaid(own: Any, overlay: dict[str, Any]) -> Any:
    """``own`` (a scenario's section) with ``overlay``'s keys over it, nested sections merged
    (a section that is not a mapping is left as it is: that is the error to report)."""
    if own is not None and not isinstance(own, dict):
        return own
    merged = dict(own or {})
    for key, value in overlay.items():
        below = merged.get(key)
        merged[key] = (_overlaid(below, value) if isinstance(value, dict)
                       and isinstance(below, dict) else value)
    return merged


def with_model_file(doc: Any, model_file: Path) -> Any:
    """A scenario document with ``model_file``'s model (and controller) keys over its own (a
    document that is not a mapping is left as it is: that is the error to report)."""
    overlay = load_model_overlay(model_file)
    if doc is not None and not isinstance(doc, dict):
        return doc
    data = dict(doc or {})
    for section, values in overlay.items():
        data[section] = _overlaid(data.get(section), values)
    return data


def load_scenario(path: Path | None, model_file: Path | None = None) -> Scenario:
    """Parse a scenario file over the defaults (None: the defaults alone); ``model_file``'s
    model section, when given, overlays the scenario's (its keys win)."""
    data = None if path is None else read_scenario_file(path)
    if isinstance(data, dict) and VEHICLES_KEY in data:
        raise ScenarioError(VEHICLES_KEY, f'{path}: several vehicles: this command runs one '
                            '(robosalmon sim and robosalmon mission run them all)')
    if model_file is not None:
        data = with_model_file(data, model_file)
    return scenario_from_mapping(data)


def read_scenario_file(path: Path) -> Any:
    """A scenario or mission file as plain data (None: empty)."""
    if not path.is_file():
        raise ScenarioError('', f'{path}: no such file')
    data = load_yaml(path)
    if data is not None and not isinstance(data, dict):
        raise ScenarioError('', f'{path}: the top level must be a mapping')
    return data


def is_world(path: Path | None) -> bool:
    """True when the file at ``path`` has ``vehicles:`` (several fish); False for a file that
    cannot be read (its loader says why)."""
    if path is None:
        return False
    try:
        data = read_scenario_file(path)
    except ScenarioError:
        return False
    return isinstance(data, dict) and VEHICLES_KEY in data


def vehicle_documents(data: dict[str, Any]) -> list[dict[str, Any]]:
    """Each vehicle's own scenario document from a mission file with ``vehicles:``: the file's
    keys with the vehicle's over them (its sections merged key by key, its waypoints instead of
    the file's) and its namespace.

    Raises:
        ScenarioError: no vehicle list, an item that is no mapping or has no namespace, a key
            a vehicle may not set (time and the current are the world's), a top-level
            namespace.
    """
    vehicles = data[VEHICLES_KEY]
    if not isinstance(vehicles, list) or not vehicles:
        raise ScenarioError(VEHICLES_KEY, 'expected a list of vehicles, each with a namespace')
    if len(vehicles) > MAX_VEHICLES:
        raise ScenarioError(VEHICLES_KEY, f'{len(vehicles)} vehicles: at most {MAX_VEHICLES}')
    if 'namespace' in data:
        raise ScenarioError('namespace', f'each of the {VEHICLES_KEY} names its own namespace')
    shared = {key: value for key, value in data.items() if key != VEHICLES_KEY}
    # the file's own keys are checked as they stand, also those every vehicle sets again
    resolve_scenario(shared, load_defaults())
    docs = []
    for i, vehicle in enumerate(vehicles):
        where = f'{VEHICLES_KEY}[{i}]'
        if not isinstance(vehicle, dict):
            raise ScenarioError(where, f'expected a mapping, got {type(vehicle).__name__}')
        if 'namespace' not in vehicle:
            raise ScenarioError(f'{where}.namespace', 'missing: each vehicle names its namespace')
        for key in vehicle:
            if key not in VEHICLE_KEYS:
                raise ScenarioError(f'{where}.{key}', 'a vehicle may set only '
                                    f'{", ".join(VEHICLE_KEYS)}; time and the current are '
                                    "the world's")
        if not isinstance(vehicle['namespace'], str):
            raise ScenarioError(f'{where}.namespace', 'expected a string')
        doc = dict(shared)
        for key, value in vehicle.items():
            doc[key] = (_overlaid(doc.get(key), value) if isinstance(value, dict)
                        and isinstance(doc.get(key), dict) else value)
        doc['namespace'] = absolute_namespace(f'{where}.namespace', vehicle['namespace'])
        docs.append(doc)
    return docs


def load_world(path: Path, model_file: Path | None = None) -> World:
    """A mission file with ``vehicles:``, each vehicle's merged scenario parsed over the
    defaults (``model_file`` over each, as :func:`load_scenario` does).

    Raises:
        ScenarioError: naming the vehicle (``vehicles[1]``) and the key at fault.
    """
    data = read_scenario_file(path)
    if not isinstance(data, dict) or VEHICLES_KEY not in data:
        raise ScenarioError(VEHICLES_KEY, f'{path}: no {VEHICLES_KEY}: list')
    scenarios = []
    for i, doc in enumerate(vehicle_documents(data)):
        if model_file is not None:
            doc = with_model_file(doc, model_file)
        try:
            scenarios.append(scenario_from_mapping(doc))
        except ScenarioError as exc:
            shared = {key: value for key, value in data.items() if key != VEHICLES_KEY}
            try:  # the file's own keys at fault (two that cannot go together): said as such
                scenario_from_mapping(with_model_file(shared, model_file)
                                      if model_file is not None else shared)
            except ScenarioError as own:
                if own.key == exc.key:
                    raise own from None
            raise ScenarioError(f'{VEHICLES_KEY}[{i}] ({doc["namespace"]})', str(exc)) from None
    return World(tuple(scenarios))


def load_calibration(path: Path | None = None) -> 'ServoCalibration':
    """The servo calibration (default: config/servo_calibration.yaml); CalibrationError names
    the file and the key at fault."""
    from robosalmon_ros.board.servo_calibration import CalibrationError, calibration_from_mapping

    path = path or config_dir() / CALIBRATION_FILE
    try:
        data = load_yaml(path)
    except ScenarioError as exc:
        raise CalibrationError(str(exc)) from None
    try:
        return calibration_from_mapping(data)
    except CalibrationError as exc:
        raise CalibrationError(f'{path}: {exc}') from None
