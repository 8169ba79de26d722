"""
Message type names and their complete ``ros2msg`` definitions, read from the ament index.

A channel's schema holds the ``.msg`` text of its type with every nested type appended once
after a line of 80 ``=`` and a ``MSG: pkg/Type`` line, the layout of rosbag2's MCAP storage
plugin, so that a reader without the interface packages can decode the log.
"""

import os
from pathlib import Path
import re
from typing import Dict, List, Optional, Sequence, Tuple

from gradnmpc_ros.logs.mcap_io.errors import SchemaError
from gradnmpc_ros.logs.mcap_io.format import DEFINITION_SEPARATOR

_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))
_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)$')


def normalize_type(type_name: str) -> str:
    """Return ``pkg/msg/Type`` for ``pkg/Type`` or ``pkg/msg/Type``; ValueError otherwise."""
    match = _TYPE_RE.match(str(type_name).strip())
    if match is None:
        raise ValueError(f'message type {type_name!r} is not of the form pkg/msg/Type')
    package, namespace, name = match.groups()
    return f'{package}/{namespace or "msg"}/{name}'


def _short_type(type_name: str) -> str:
    package, namespace, name = normalize_type(type_name).split('/')
    return f'{package}/{name}' if namespace == 'msg' else f'{package}/{namespace}/{name}'


def ament_prefixes() -> List[Path]:
    """Return the install prefixes of ``AMENT_PREFIX_PATH`` in search order."""
    return [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def _find_definition_file(type_name: str, prefixes: Sequence[Path]) -> Path:
    package, namespace, name = normalize_type(type_name).split('/')
    for prefix in prefixes:
        marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
        candidate = prefix / 'share' / package / namespace / f'{name}.msg'
        if marker.exists() and candidate.is_file():
            return candidate
    where = ', '.join(str(p) for p in prefixes) or 'no prefix (AMENT_PREFIX_PATH is empty)'
    raise SchemaError(f'no definition {package}/{namespace}/{name}.msg in the ament index of '
                      f'{where}')


def msg_dependencies(text: str, package: str) -> List[str]:
    """
    Return the non-primitive field types of a ``.msg`` text as ``pkg/Type``, in order.

    Parameters
    ----------
    text : str
        Contents of a ``.msg`` file.
    package : str
        Package of that file; a field type without a package belongs to it.

    Returns
    -------
    list of str
        Each nested type once, in order of first appearance.

    """
    found: List[str] = []
    for raw_line in text.splitlines():
        line = raw_line.strip()
        if not line or line.startswith('#'):
            continue
        field_type = line.split()[0]
        field_type = field_type.split('[', 1)[0].split('<=', 1)[0]
        if field_type in _PRIMITIVES:
            continue
        dep = field_type if '/' in field_type else f'{package}/{field_type}'
        dep = _short_type(dep)
        if dep not in found:
            found.append(dep)
    return found


_definition_cache: Dict[Tuple[str, Tuple[Path, ...]], str] = {}


def message_definition(type_name: str, prefixes: Optional[Sequence[Path]] = None) -> str:
    """
    Return the complete ``ros2msg`` definition text of a message type.

    The top-level ``.msg`` text comes first; each nested type follows once (depth first, in
    order of appearance) after a line of 80 ``=`` and a line ``MSG: pkg/Type``, the layout of
    rosbag2's MCAP storage plugin.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` or ``pkg/Type``.
    prefixes : sequence of Path, optional
        Install prefixes to search (default: ``AMENT_PREFIX_PATH``).

    Raises
    ------
    SchemaError
        If the type or one of its dependencies has no ``.msg`` file in the index.

    """
    prefix_tuple = tuple(Path(p) for p in (ament_prefixes() if prefixes is None else prefixes))
    key = (normalize_type(type_name), prefix_tuple)
    if key in _definition_cache:
        return _definition_cache[key]
    seen = {_short_type(type_name)}

    def expand(name: str, depth: int) -> str:
        if depth > 50:
            raise SchemaError(f'definition of {type_name} nests deeper than 50 levels')
        text = _find_definition_file(name, prefix_tuple).read_text(encoding='utf-8')
        parts = [text]
        for dep in msg_dependencies(text, name.split('/')[0]):
            if dep in seen:
                continue
            seen.add(dep)
            parts.append(f'\n{DEFINITION_SEPARATOR}\nMSG: {dep}\n')
            parts.append(expand(dep, depth + 1))
        return ''.join(parts)

    result = expand(key[0], 0)
    _definition_cache[key] = result
    return result
