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
          ('hardware', 'bag', 'study', 'fit', 'live'), ('nodes',), ('commands',), ('cli',)]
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


def _layer(module: str) -> int:
    parts = module.split('.')
    top = parts[1] if len(parts) > 1 else ''
    for level, names in enumerate(LAYERS):
        if top in names or (top == 'cli' and 'cli' in names):
            return level
    return -1  # the package root (__init__: the version)


def test_no_module_imports_from_a_layer_above_it() -> None:
    wrong = []
    for path in sources():
        module = 'robosalmon_ros.' + '.'.join(path.relative_to(PACKAGE).with_suffix('').parts)
        own = _layer(module)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                targets = [node.module]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for target in targets:
                if target.startswith('robosalmon_ros.') and _layer(target) > own:
                    wrong.append(f'{module} imports {target}')
    assert wrong == []


def test_core_imports_nothing_of_the_package_outside_core() -> None:
    for path in (PACKAGE / 'core').glob('*.py'):
        for line in path.read_text().splitlines():
            match = re.match(r'\s*(?:from|import) (robosalmon_ros\.\w+)', line)
            if match:
                assert match.group(1) == 'robosalmon_ros.core', f'{path.name}: {line}'


def test_a_type_name_from_a_file_imports_only_installed_interface_packages() -> None:
    """A bag's schema named `this/msg/X` made the replayer import `this` (issue 14, item 8):
    a name read from a file must never decide which module runs."""
    import subprocess
    import sys

    probe = ('from robosalmon_ros.interface.topics import interface_class\n'
             'for name in ("this/msg/X", "antigravity/msg/X", "os/msg/path", "std_msgs/../x"):\n'
             '    try:\n'
             '        interface_class(name)\n'
             '    except (ImportError, AttributeError, ValueError) as exc:\n'
             '        print("refused", name, type(exc).__name__)\n'
             'import sys\n'
             'print("imported:", [m for m in ("this", "antigravity") if m in sys.modules])\n'
             'print(interface_class("nav_msgs/msg/Odometry").__name__)\n')
    done = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                          timeout=60, check=True)
    assert done.stdout.splitlines() == [
        'refused this/msg/X ImportError', 'refused antigravity/msg/X ImportError',
        'refused os/msg/path ImportError', 'refused std_msgs/../x ValueError',
        'imported: []', 'Odometry'], done.stdout


def test_the_early_signal_handler_knows_every_node_executable() -> None:
    """nodes/__init__.py lists the executables itself (importing the schema there would delay
    the handler it installs): the list must be the schema's nodes and setup.py's scripts."""
    import re as regex

    from robosalmon_ros.interface.parameters import NODES
    from robosalmon_ros.nodes import EXECUTABLES

    scripts = regex.findall(r"'(\w+) = robosalmon_ros\.nodes\.",
                            (PACKAGE.parent / 'setup.py').read_text())
    assert set(EXECUTABLES) == set(NODES) == set(scripts)


def test_the_parent_watch_reads_the_variable_the_supervisor_sets() -> None:
    """nodes/__init__.py keeps its own copy of the variable's name (it runs before any heavy
    import): the two must be one name, or no node would watch its command."""
    from robosalmon_ros import nodes
    from robosalmon_ros.runtime import supervisor

    assert nodes.PARENT_PID_ENV == supervisor.PARENT_PID_ENV
