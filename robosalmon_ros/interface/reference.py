"""The generated files: config/sim.yaml and the README's parameter reference.

Both are derived from the schema (:mod:`robosalmon_ros.interface.parameters`) and the config
files; ``tools/generate_config.py`` writes them and test/test_parameters.py checks that the
shipped copies are what it would write.
"""

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from robosalmon_ros.interface.graph import sim_params_document
from robosalmon_ros.interface.parameters import (
    NODES,
    SCENARIO,
    nested_get,
    node_defaults,
    resolve_scenario,
)
from robosalmon_ros.interface.schema import Spec

BEGIN = '<!-- BEGIN generated parameter reference (tools/generate_config.py) -->'
END = '<!-- END generated parameter reference -->'

__all__ = ['BEGIN', 'END', 'generated_files', 'parameter_reference', 'replace_reference',
           'sim_params_document']


def _value_text(value: Any) -> str:
    if value is None:
        return 'null'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:g}'
    if isinstance(value, list) and value and isinstance(value[0], Mapping):
        return f'{len(value)} items'
    if isinstance(value, list):
        return '[' + ', '.join(_value_text(v) for v in value) + ']'
    return f'`{value}`' if value != '' else "''"


def _allowed(spec: Spec) -> str:
    text = spec.allowed()
    return text.replace('|', '\\|')


def _row(name: str, spec: Spec, value: Any, flags: str) -> str:
    unit = spec.unit or ''
    return (f'| `{name}` | {spec.kind} | {unit} | {_value_text(value)} | {_allowed(spec)} | '
            f'{flags} | {spec.description} |')


HEADER = ('| name | type | unit | default | allowed | flags | description |\n'
          '|---|---|---|---|---|---|---|')


def parameter_reference(defaults: Mapping[str, Any]) -> str:
    """The Markdown reference: every scenario key, then every node's parameters, each with its
    type, unit, default, allowed values and description."""
    scenario = resolve_scenario({}, defaults)
    lines = ['#### Scenario and mission keys', '',
             'Defaults from `config/defaults.yaml` (the PID gains from '
             '`config/identified_model.yaml`, `pid_design`).', '', HEADER]
    lines += [_row(key, spec, nested_get(scenario, key), '') for key, spec in SCENARIO.items()]
    lines += ['', '#### Node parameters', '',
              'r/o: read-only (start-up only). "from `key`": a mission sets it from that '
              "scenario key; the default shown is the default scenario's. The others default "
              'to `config/defaults.yaml`, section `nodes:`.']
    for node, params in NODES.items():
        values = node_defaults(node, defaults)
        lines += ['', f'`{node}`:', '', HEADER]
        for param in params:
            flags = 'r/o' if param.read_only else ''
            if param.scenario is not None:
                source = param.scenario + (f'[].{param.column}' if param.column else '')
                flags = ', '.join(f for f in (flags, f'from `{source}`') if f)
            lines.append(_row(param.name, param.spec, values[param.name], flags))
    return '\n'.join(lines) + '\n'


def replace_reference(readme: str, defaults: Mapping[str, Any]) -> str:
    """The README's text with its generated block (between BEGIN and END) made anew.

    Raises:
        ValueError: the README lacks the markers.
    """
    pattern = re.compile(re.escape(BEGIN) + r'.*?' + re.escape(END), re.S)
    if not pattern.search(readme):
        raise ValueError('README.md lacks the generated-reference markers')
    block = f'{BEGIN}\n{parameter_reference(defaults)}{END}'
    return pattern.sub(lambda _: block, readme)


def generated_files(config: Path) -> dict[Path, str]:
    """What the generated files of the config folder ``config`` should hold: its sim.yaml, and
    the reference block of the README beside it (a source checkout), from its own defaults."""
    from robosalmon_ros.interface.config import load_defaults_from

    defaults = load_defaults_from(config)
    files = {config / 'sim.yaml': sim_params_document(defaults)}
    readme = config.parent / 'README.md'
    if readme.is_file():
        text = readme.read_text(encoding='utf-8')
        if BEGIN in text:
            files[readme] = replace_reference(text, defaults)
    return files


def stale_files(config: Path) -> list[Path]:
    """The generated files of ``config`` that differ from what they should hold."""
    return [path for path, text in generated_files(config).items()
            if not path.is_file() or path.read_text(encoding='utf-8') != text]


def write_generated(config: Path) -> list[Path]:
    """Write the stale generated files of ``config``; returns them."""
    files = generated_files(config)
    stale = stale_files(config)
    for path in stale:
        path.write_text(files[path], encoding='utf-8')
    return stale
