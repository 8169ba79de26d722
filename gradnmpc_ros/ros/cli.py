"""
The command-line surface the executables share: help, ROS arguments, params files, configs.

Every executable answers ``-h``/``--help`` with its usage, its parameters and an example, and
exits 0 without starting a node (:func:`node_parser` for the nodes, whose parameters come from
the one table in :mod:`gradnmpc_ros.ros.params`). A bad start-up argument is one line naming
the file or the parameter and exit code 2, never a traceback: :func:`check_params_file` looks at
a ``--params-file`` before rcl does, :func:`unknown_parameters` finds the names a node was given
but did not declare, :func:`source_of` says where a parameter came from. Shipped configs are
found by name in the installed ``share/gradnmpc_ros/config`` (:func:`resolve_config`,
:func:`find_params_file`), as ``ros2 launch ... config:=`` does, by ``experiment`` and by the
nodes' ``--params-file`` alike.

Nothing here imports rclpy (``experiment`` and ``paper`` use it before any ROS start-up).
"""

import argparse
import difflib
import os
import pathlib
import textwrap
from typing import List, Optional, Sequence, Tuple

import yaml

PACKAGE = 'gradnmpc_ros'
EXIT_BAD_ARGUMENTS = 2

#: What rcl takes after ``--ros-args``, for the usage line of the nodes.
ROS_USAGE = '[--ros-args [--params-file FILE] [-p NAME:=VALUE ...] [-r FROM:=TO ...]]'


class StartupError(Exception):
    """A bad command line or params file: the message is the one line to print (exit 2)."""


def split_ros_args(argv: Sequence[str]) -> Tuple[List[str], List[str]]:
    """
    Split a command line (without the program name) into (our arguments, ROS arguments).

    ROS arguments are the ``--ros-args ... [--]`` sections; everything else is ours, including
    ``from:=to`` items that rcl would otherwise take for legacy remap rules.
    """
    ours, ros, inside = [], [], False
    for item in argv:
        if item == '--ros-args':
            inside = True
            ros.append(item)
        elif inside and item == '--':
            inside = False
            ros.append(item)
        elif inside:
            ros.append(item)
        else:
            ours.append(item)
    return ours, ros


def _values_of(ros_args: Sequence[str], flags: Tuple[str, ...]) -> List[str]:
    """Return the values that follow any of ``flags`` in the ROS arguments."""
    return [ros_args[i + 1] for i, item in enumerate(ros_args[:-1]) if item in flags]


def params_files(ros_args: Sequence[str]) -> List[str]:
    """Return the ``--params-file`` paths of the ROS arguments, in order."""
    return _values_of(ros_args, ('--params-file',))


def param_rules(ros_args: Sequence[str]) -> List[Tuple[str, str]]:
    """Return the ``-p [node:]name:=value`` rules as (name, rule text)."""
    rules = []
    for rule in _values_of(ros_args, ('-p', '--param')):
        target = rule.partition(':=')[0]
        rules.append((target.rpartition(':')[2], rule))
    return rules


def check_params_file(path: str) -> Optional[str]:
    """
    Return why rcl could not use ``path`` as a params file (one line), or None.

    Checks that it exists (a name without a folder may be a shipped config, see
    :func:`find_params_file`), is a readable file, is YAML and maps node names to sections;
    the finer rules stay rcl's (its error is shortened to one line by the caller).
    """
    file = find_params_file(path)
    if file is None:
        return f'params file {path}: no such file{_shipped_hint(pathlib.Path(path).name)}'
    if not file.is_file():
        return f'params file {path}: not a file'
    try:
        text = file.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        return f'params file {path}: cannot read it ({getattr(exc, "strerror", None) or exc})'
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        return f'params file {path}: not valid YAML{where}: {problem}'
    if not isinstance(data, dict) or not data:
        return (f'params file {path}: expected node sections (e.g. "/**/controller: '
                f'ros__parameters: {{...}}"), got {type(data).__name__}')
    return None


def _file_parameters(path: str) -> List[str]:
    """Return every parameter name under a ``ros__parameters`` key of a params file."""
    try:
        data = yaml.safe_load((find_params_file(path) or pathlib.Path(path)).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return []
    names = []

    def flatten(prefix, value):
        if isinstance(value, dict):
            for key, item in value.items():
                flatten(f'{prefix}.{key}' if prefix else str(key), item)
        else:
            names.append(prefix)

    def walk(section):
        if not isinstance(section, dict):
            return
        for key, value in section.items():
            if key == 'ros__parameters':
                flatten('', value)
            else:
                walk(value)
    walk(data)
    return names


def sections_for(path: str, node_name: str) -> Optional[List[str]]:
    """
    Return a params file's top-level sections, or None if one may apply to ``node_name``.

    A section applies when its last name component is the node's name or a wildcard (``/**``,
    ``/**/controller``, ``controller``, ``/robot1/controller``); rcl's full matching also looks
    at the namespace, so None means "maybe", a list means "certainly none".
    """
    try:
        data = yaml.safe_load((find_params_file(path) or pathlib.Path(path)).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    if not isinstance(data, dict):
        return None
    keys = [str(key) for key in data]
    for key in keys:
        if key.rstrip('/').split('/')[-1] in (node_name, '*', '**'):
            return None
    return keys


def source_of(name: str, ros_args: Sequence[str]) -> str:
    """Say where parameter ``name`` came from: ``-p <rule>`` or ``in <params file>``."""
    rules = [rule for target, rule in param_rules(ros_args) if target == name]
    if rules:
        return f'-p {rules[-1]}'
    for path in reversed(params_files(ros_args)):
        if name in _file_parameters(path):
            return f'in {path}'
    return 'from the command line'


def unknown_parameters(overrides: Sequence[str], declared) -> List[str]:
    """Return the override names a node did not declare (``qos_overrides.*`` are rclpy's)."""
    return sorted(name for name in overrides
                  if name not in declared and not name.startswith('qos_overrides.'))


def unknown_parameter_message(name: str, known: Sequence[str], ros_args: Sequence[str],
                              prog: str) -> str:
    """Return the one line for an unknown parameter, with the closest known name."""
    close = difflib.get_close_matches(name, list(known), n=1)
    hint = f"did you mean '{close[0]}'? " if close else ''
    return (f"unknown parameter '{name}' ({source_of(name, ros_args)}); {hint}"
            f'`{prog} --help` lists the parameters')


def config_dir() -> pathlib.Path:
    """Return the installed config folder (share/gradnmpc_ros/config), else the source one."""
    try:
        from ament_index_python.packages import get_package_share_directory
        installed = pathlib.Path(get_package_share_directory(PACKAGE), 'config')
        if installed.is_dir():
            return installed
    except (ImportError, LookupError, ValueError):
        pass
    return pathlib.Path(__file__).resolve().parents[2] / 'config'


def shipped_configs() -> List[str]:
    """Return the names of the shipped configs (``unicycle.yaml``, ...), sorted."""
    folder = config_dir()
    return sorted(p.name for p in folder.glob('*.yaml')) if folder.is_dir() else []


def _shipped_hint(name: str) -> str:
    configs = shipped_configs()
    if not configs:
        return ''
    if name in configs:  # a path to a shipped config from elsewhere: its name alone finds it
        return f"; for the shipped config of that name, write just '{name}'"
    close = difflib.get_close_matches(name, configs, n=1, cutoff=0.8)
    hint = f"; did you mean '{close[0]}'?" if close else ''
    return f'{hint} (shipped configs in {config_dir()}: {", ".join(configs)})'


def find_params_file(name: str) -> Optional[pathlib.Path]:
    """
    Return the file ``name`` names: the path if it exists, else a shipped config, else None.

    A name without a folder that is not a file here (``unicycle.yaml``, ``unicycle``) is looked
    up in the installed ``share/gradnmpc_ros/config`` (:func:`config_dir`), as ``experiment``
    and launch's ``config:=`` do, and so is one in ``tracking/`` (``tracking/unicycle_figure8``,
    the tracking configs); a path that exists is always taken as it is.
    """
    path = pathlib.Path(name)
    folder = path.parent if path.parent.parts == ('tracking',) else pathlib.Path()
    if path.exists() or not name or (folder == pathlib.Path() and (
            os.sep in name or (os.altsep and os.altsep in name))):
        return path if path.exists() else None
    stem = path.name if path.name.endswith(('.yaml', '.yml')) else path.name + '.yaml'
    shipped = config_dir() / folder / stem
    return shipped if shipped.is_file() else None


def with_shipped_params_files(argv: Sequence[str]) -> List[str]:
    """
    Return ``argv`` with each ``--params-file NAME`` of a shipped config given its full path.

    rcl opens a params file by path only; :func:`find_params_file` says what a name means.
    """
    out, inside = list(argv), False
    for index, item in enumerate(out[:-1]):
        inside = item == '--ros-args' or (inside and item != '--')
        if inside and item == '--params-file':
            found = find_params_file(out[index + 1])
            if found is not None:
                out[index + 1] = str(found)
    return out


def resolve_config(name: str) -> pathlib.Path:
    """
    Return the params file for ``name``: a path if one exists, else a shipped config by name.

    ``unicycle.yaml`` and ``unicycle`` both name ``share/gradnmpc_ros/config/unicycle.yaml``,
    as launch's ``config:=`` does. Raise :class:`StartupError` listing the shipped configs if
    neither exists.
    """
    found = find_params_file(name)
    if found is not None and found.is_file():
        return found
    shipped = '' if os.sep in name else ', and no shipped config of that name'
    raise StartupError(f'{name}: no such file{shipped}{_shipped_hint(pathlib.Path(name).name)}')


def parameter_help(table) -> str:
    """Render a :class:`~gradnmpc_ros.ros.params.ParamTable` for ``--help`` (plain text)."""
    from gradnmpc_ros.ros.param_kinds import show
    lines = []
    for spec in table:
        default = spec.default if spec.type == 'string' else show(spec.default)
        flags = ', read-only' if spec.read_only else ''
        head = f'  {spec.name} ({spec.type}{flags}, default {default}'
        rule = spec.rule()
        head += f'; {rule})' if rule else ')'
        lines.append(head)
        lines += textwrap.wrap(spec.description.replace('`', ''), 92,
                               initial_indent=' ' * 6, subsequent_indent=' ' * 6)
    return '\n'.join(lines)


def epilog(examples: Sequence[str], sections: Sequence[Tuple[str, str]] = ()) -> str:
    """Return the text after the options in ``--help``: titled sections, then examples."""
    parts = [f'{title}:\n{body}' for title, body in sections]
    parts.append('examples:\n' + '\n'.join(f'  {line}' for line in examples))
    return '\n\n'.join(parts)


def help_parser(prog: str, description: str, examples: Sequence[str],
                sections: Sequence[Tuple[str, str]] = (), usage: Optional[str] = None,
                **kwargs) -> argparse.ArgumentParser:
    """Return an argparse parser whose ``--help`` ends with ``sections`` and ``examples``."""
    return argparse.ArgumentParser(
        prog=prog, usage=usage, description=description, epilog=epilog(examples, sections),
        formatter_class=argparse.RawDescriptionHelpFormatter, **kwargs)


#: The help of ``--managed`` (the nodes that have it, and ``fleet``, ``experiment``).
MANAGED_HELP = ('run as a managed (lifecycle) node: unconfigured at start, then `ros2 lifecycle '
                'set <node> configure` and `activate` (doc/nodes.md, Managed nodes)')


def node_parser(prog: str, description: str, table, examples: Sequence[str],
                topics: str = '', managed: bool = False) -> argparse.ArgumentParser:
    """
    Return the command line of a node whose only options are ROS arguments (and ``--managed``).

    ``--help`` lists the node's parameters from ``table``, the shipped params files and the
    examples (``{config}`` in them is the installed config folder); any other non-ROS argument
    is refused (argparse: one line, exit 2). With ``managed`` the node takes ``--managed``
    (:mod:`gradnmpc_ros.ros.lifecycle`).
    """
    examples = [line.format(config=config_dir()) for line in examples]
    sections = [(f'parameters (set with -p NAME:=VALUE or --params-file; '
                 f'`ros2 param describe /{prog} NAME` on a running node)', parameter_help(table))]
    if topics:
        sections.append(('topics and services', topics))
    configs = shipped_configs()
    if configs:
        sections.append((f'shipped params files ({config_dir()})',
                         textwrap.fill(', '.join(configs), 92, initial_indent='  ',
                                       subsequent_indent='  ')))
    flag = ' [--managed]' if managed else ''
    parser = help_parser(prog, textwrap.fill(description, 92), examples, sections,
                         usage=f'ros2 run {PACKAGE} {prog} [-h]{flag} {ROS_USAGE}')
    if managed:
        parser.add_argument('--managed', action='store_true', help=MANAGED_HELP)
    return parser
