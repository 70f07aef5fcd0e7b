"""The graph contract is written once: topic names in the registry, parameter ranges in the
schema, the layers import only downwards (issue 13)."""

import ast
import re
from pathlib import Path

from robosalmon_ros.interface.topics import SERVICES, TOPICS

PACKAGE = Path(__file__).resolve().parent.parent / 'robosalmon_ros'
REGISTRY = PACKAGE / 'interface' / 'topics.py'
# layers, lowest first (architecture.md §1); a module imports only its own layer or lower ones
LAYERS = [('core',), ('board', 'interface'), ('runtime',),
          ('hardware', 'bag', 'study', 'fit', 'live'), ('nodes',), ('missions',), ('commands',),
          ('cli',)]
ENDPOINTS = {'create_publisher', 'create_subscription', 'create_client', 'create_service',
             'count_publishers', 'count_subscribers', 'get_publishers_info_by_topic',
             'get_subscriptions_info_by_topic', 'ActionServer', 'ActionClient'}


def sources() -> list[Path]:
    return sorted(PACKAGE.rglob('*.py'))


def strings(path: Path) -> list[tuple[int, str]]:
    return [(n.lineno, n.value) for n in ast.walk(ast.parse(path.read_text()))
            if isinstance(n, ast.Constant) and isinstance(n.value, str)]


def test_topic_names_are_written_only_in_the_registry() -> None:
    names = {t.name for t in (*TOPICS, *SERVICES)}
    # a name with a '/' is a topic wherever it stands; a one-word name ('odom', 'waypoints')
    # is also a scenario key or a role key, so for those no endpoint may be made from a literal
    slashed = {n for n in names if '/' in n}
    found = [f'{p.relative_to(PACKAGE)}:{line} {text!r}' for p in sources() if p != REGISTRY
             for line, text in strings(p) if text in slashed]
    assert found == []
    literal_endpoints = []
    for path in sources():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
            if name in ENDPOINTS and any(isinstance(a, ast.Constant) and a.value in names
                                         for a in node.args):
                literal_endpoints.append(f'{path.relative_to(PACKAGE)}:{node.lineno}')
    assert literal_endpoints == []


def test_nodes_declare_no_parameter_of_their_own() -> None:
    """Every declaration (and so every range and default) comes from the schema."""
    for path in (PACKAGE / 'nodes').glob('*.py'):
        text = path.read_text()
        assert 'declare_parameter' not in text, path.name
        assert not re.search(r'IntegerRange|FloatingPointRange|ParameterDescriptor', text)


def test_nodes_holds_only_the_executables() -> None:
    for path in (PACKAGE / 'nodes').glob('*.py'):
        if path.name == '__init__.py':
            continue
        assert re.search(r'^def main\(', path.read_text(), re.M), f'{path.name} is no node'


def module_name(path: Path, package: Path) -> str:
    """The dotted name of a module file of ``package`` (a package's __init__: the package)."""
    parts = list(path.relative_to(package.parent).with_suffix('').parts)
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _constant_prefix(node: ast.expr) -> str | None:
    """The text of a string literal, or the literal start of an f-string ('a.{b}' -> 'a.')."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr) and node.values and isinstance(
            node.values[0], ast.Constant) and isinstance(node.values[0].value, str):
        return node.values[0].value
    return None


def imported_names(tree: ast.AST, module: str, is_package: bool) -> set[str]:
    """Every name of the package a module imports, in any form: ``import a.b``, ``from a.b
    import c`` (a.b and a.b.c, which may be a module), ``from a import b``, relative imports,
    and importlib.import_module / __import__ of a literal (an f-string: its literal start)."""
    own_package = module if is_package else module.rpartition('.')[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = own_package.split('.')[:len(own_package.split('.')) - (node.level - 1)]
                target = '.'.join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ''
            found.add(target)
            found.update(f'{target}.{alias.name}' for alias in node.names)
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
            if name in ('import_module', '__import__'):
                text = _constant_prefix(node.args[0])
                if text:
                    found.add(text.rstrip('.'))
    return {name for name in found if name.split('.')[0] == PACKAGE.name}


def module_targets(source: str, module: str, is_package: bool, modules: set[str]) -> set[str]:
    """The modules of ``modules`` that a module's ``source`` imports (a name that is no module,
    ``from a.b import function``, counts as its module a.b)."""
    targets = set()
    for name in imported_names(ast.parse(source), module, is_package):
        while name and name not in modules:
            name = name.rpartition('.')[0]
        if name and name != module:
            targets.add(name)
    return targets


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    """Each module of ``package`` and the modules of the package it imports."""
    paths = {module_name(p, package): p for p in sorted(package.rglob('*.py'))}
    return {module: module_targets(path.read_text(), module, path.name == '__init__.py',
                                   set(paths)) for module, path in paths.items()}


def layer_of(module: str) -> int:
    top = module.split('.')[1] if '.' in module else ''
    return next((level for level, names in enumerate(LAYERS) if top in names), -1)


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """``a imports b`` for each import from a layer above a module's own (the package root, the
    version, sits below every layer)."""
    return sorted(f'{module} imports {target}' for module, targets in graph.items()
                  for target in targets if layer_of(target) > layer_of(module))


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected sets of two or more modules (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for target in sorted(graph.get(module, ())):
            if target not in index:
                visit(target)
                low[module] = min(low[module], low[target])
            elif target in stack:
                low[module] = min(low[module], index[target])
        if low[module] == index[module]:
            component = []
            while True:
                top = stack.pop()
                component.append(top)
                if top == module:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return cycles


def test_no_module_imports_from_a_layer_above_it() -> None:
    graph = import_graph()
    assert all(layer_of(module) >= 0 for module in graph if module != PACKAGE.name), sorted(
        module for module in graph if layer_of(module) < 0)  # a folder LAYERS does not know
    assert upward_imports(graph) == []


def test_the_import_graph_has_no_cycle() -> None:
    assert import_cycles(import_graph()) == []


def test_the_checks_find_a_planted_upward_import_and_a_planted_circle() -> None:
    """The checks above with one fault planted in a module's source each time: every form of
    an upward import in runtime/, and a circle between two commands."""
    graph = import_graph()
    modules = set(graph)

    def planted(module: str, path: Path, extra: str) -> dict[str, set[str]]:
        source = path.read_text() + extra
        return {**graph, module: module_targets(source, module, False, modules)}

    signals = PACKAGE / 'runtime' / 'signals.py'
    for line in ('from robosalmon_ros import nodes', 'import robosalmon_ros.nodes.world_clock',
                 'from robosalmon_ros.nodes import world_clock', 'from ..nodes import EXECUTABLES',
                 'from .. import missions',
                 "importlib.import_module('robosalmon_ros.commands.mission')",
                 "importlib.import_module(f'robosalmon_ros.commands.{name}')"):
        wrong = upward_imports(planted('robosalmon_ros.runtime.signals', signals,
                                       f'\n\ndef _planted() -> None:\n    {line}\n'))
        assert wrong and all(w.startswith('robosalmon_ros.runtime.signals imports '
                                          'robosalmon_ros.') for w in wrong), line
    circle = planted('robosalmon_ros.commands.fleet', PACKAGE / 'commands' / 'fleet.py',
                     '\n\nfrom robosalmon_ros.commands import mission\n')
    assert import_cycles(circle) == [
        ['robosalmon_ros.commands.fleet', 'robosalmon_ros.commands.mission']]
