"""ROS 2 message definitions as rosbag2 stores them in an MCAP schema (encoding ``ros2msg``).

The text is the type's own ``.msg`` file, then each type it depends on, recursively, as
``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n" + text`` (what rosbag2's local message definition source
writes). The ``.msg`` files come from the ``share/<pkg>/msg`` folders of this environment (the ROS
wheels ship them; ``robosalmon_msgs`` is built into the venv and into ``install/``).
"""

import os
import sys
from functools import cache
from pathlib import Path

from robosalmon_ros.core.errors import RoboSalmonError

SEPARATOR = '=' * 80
PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring',
))


class MessageDefinitionError(RoboSalmonError):
    """A message type whose ``.msg`` file is not found in this environment."""


def share_dirs() -> list[Path]:
    """Where ``share/<pkg>`` folders are looked for: this Python's prefix, AMENT_PREFIX_PATH and
    the workspace's ``install/`` prefixes."""
    dirs = [Path(sys.prefix) / 'share']
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share')
    install = Path(__file__).resolve().parents[2] / 'install'
    if install.is_dir():
        dirs.extend(p / 'share' for p in sorted(install.iterdir()) if p.is_dir())
    return dirs


@cache
def msg_text(type_name: str) -> str:
    """The ``.msg`` text of ``pkg/msg/Type`` (or ``pkg/Type``); of ``pkg/srv/Name``, the
    ``.srv`` text (request, ``---``, response)."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3:
        raise MessageDefinitionError(f'{type_name!r} is not a pkg/msg/Type name')
    pkg, kind, name = parts
    for share in share_dirs():
        path = share / pkg / kind / f'{name}.{kind}'
        if path.is_file():
            return path.read_text()
    raise MessageDefinitionError(f'no {pkg}/{kind}/{name}.{kind} under {share_dirs()}')


def fields(text: str) -> list[tuple[str, str]]:
    """(type, name) of each field of a ``.msg`` text, in order; comments and constants
    (``NAME=value``) left out, array and bound suffixes kept on the type."""
    out = []
    for line in text.splitlines():
        words = line.split('#', 1)[0].split()
        if len(words) < 2 or '=' in words[1] or (len(words) > 2 and words[2].startswith('=')):
            continue
        out.append((words[0], words[1]))
    return out


def dependencies(type_name: str, text: str) -> list[str]:
    """The non-primitive field types of a ``.msg`` text, as ``pkg/msg/Type``, in order."""
    pkg = type_name.split('/')[0]
    found: list[str] = []
    for field_type, _ in fields(text):
        base = field_type.split('[')[0].split('<=')[0]
        if base in PRIMITIVES:
            continue
        if base == 'Header':
            base = 'std_msgs/Header'
        if '/' not in base:
            base = f'{pkg}/{base}'
        full = f'{base.split("/")[0]}/msg/{base.split("/")[-1]}'
        if full not in found:
            found.append(full)
    return found


def starts_with_header(type_name: str) -> bool:
    """Whether the type's first field is a std_msgs/Header (False for an unknown type)."""
    try:
        first = fields(msg_text(type_name))[:1]
    except MessageDefinitionError:
        return False
    return bool(first) and first[0][0] in ('std_msgs/Header', 'Header')


@cache
def message_definition(type_name: str) -> str:
    """The full rosbag2 ``ros2msg`` definition of a type: its text and every dependency."""
    root = msg_text(type_name)
    out = [root]
    seen = {type_name}
    queue = dependencies(type_name, root)
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = msg_text(dep)
        pkg, _, name = dep.split('/')
        out.append(f'\n{SEPARATOR}\nMSG: {pkg}/{name}\n{text}')
        queue.extend(d for d in dependencies(dep, text) if d not in seen)
    return ''.join(out)
