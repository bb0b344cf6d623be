"""
Which node declares which parameter, known without starting it (no rclpy).

``p3at launch --set NAME=VALUE`` uses this to send an override only to the nodes that have
that parameter (and to check it before anything starts); ``p3at sim`` and ``p3at compare``
use it to read the same YAML sections the nodes would read.  The nodes and their sections
are the roster's (:mod:`.roster`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Iterable, Sequence

from . import roster
from .params_file import parse_assignment
from .path_file import read_path_file
from ..config import ConfigError, param_specs, ParamSpec, validate_value

__all__ = ['node_specs', 'route_overrides', 'default_params_file', 'parameter_tables',
           'add_system_arguments', 'path_overrides', 'system_overrides']

#: Parameters every rclpy node has.
_COMMON = ('use_sim_time',)


def node_specs(node_name: str) -> dict[str, ParamSpec]:
    """Return every parameter of ``node_name`` (or of :data:`.roster.SIMULATION`)."""
    specs: dict[str, ParamSpec] = {}
    for cls in roster.sections(node_name):
        specs.update({s.ros_name: s for s in param_specs(cls)})
    return specs


def route_overrides(assignments: Iterable[str], node_names: Sequence[str]
                    ) -> dict[str, dict[str, Any]]:
    """
    Map ``[NODE:]NAME=VALUE`` overrides to the nodes that declare NAME, validated.

    Raises :class:`ConfigError` for a parameter no listed node has, or a bad value.
    """
    routed: dict[str, dict[str, Any]] = {n: {} for n in node_names}
    schemas = {n: node_specs(n) for n in node_names}
    for text in assignments:
        target, _, rest = text.partition(':') if ':' in text.split('=')[0] else ('', '', text)
        name, value = parse_assignment(rest)
        nodes = [target] if target else list(node_names)
        if target and target not in routed:
            raise ConfigError(f"--set {text!r}: no node '{target}' is launched "
                              f'({", ".join(node_names)})')
        takers = [n for n in nodes if name in schemas[n] or name in _COMMON]
        if not takers:
            raise ConfigError(f"--set {text!r}: no launched node has a parameter '{name}'")
        for n in takers:
            routed[n][name] = validate_value(schemas[n][name], value) \
                if name in schemas[n] else value
    return routed


def add_system_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options that ``p3at launch`` and ``p3at sim`` share: what runs, with what."""
    parser.add_argument('--estimator', choices=roster.choices('estimator'), default='mhe')
    parser.add_argument('--controller', choices=roster.choices('controller'), default='nmpc')
    parser.add_argument('--params', type=Path, default=None,
                        help='parameter file (default: the package config/p3at.yaml)')
    parser.add_argument('--set', dest='overrides', action='append', default=[],
                        metavar='[NODE:]NAME=VALUE',
                        help='override a parameter in every node that has it, or in NODE only')
    parser.add_argument('--path', type=Path, default=None, metavar='FILE',
                        help='follow the route of a path file (YAML or CSV, see p3at path '
                             'send): --set trajectory.kind=path --set path.file=FILE')


def path_overrides(path: str | Path | None) -> list[str]:
    """
    Return the ``--set`` texts that ``--path FILE`` stands for ([] without it).

    The file must be a path file with poses in it (:func:`.path_file.read_path_file`;
    ConfigError with one line otherwise); ``path.file`` gets its absolute path, so that a
    node started elsewhere finds it.
    """
    if path is None:
        return []
    poses, _ = read_path_file(path)
    if not len(poses):
        raise ConfigError(f'--path {path}: the file holds no poses')
    return ['trajectory.kind=path', f'path.file={json.dumps(str(Path(path).resolve()))}']


def system_overrides(args: argparse.Namespace) -> list[str]:
    """Return the overrides that the system options give: ``--path``, then ``--set``."""
    return path_overrides(args.path) + list(args.overrides)


def config_file(name: str) -> Path:
    """``config/NAME`` of the source tree, or of the installed package share."""
    source = Path(__file__).resolve().parents[2] / 'config' / name
    if source.is_file():
        return source
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory('p3at_nmpc')) / 'config' / name


def default_params_file() -> Path:
    """``config/p3at.yaml``: the shipped parameters."""
    return config_file('p3at.yaml')


def fastdds_profile() -> Path:
    """``config/fastdds.xml``: the Fast DDS participant profile (faster discovery)."""
    return config_file('fastdds.xml')


def parameter_tables() -> str:
    """Return the Markdown tables of every node's parameters (README's reference section)."""
    users: dict[str, list[str]] = {}
    for e in roster.ROSTER:
        for path in e.sections:
            users.setdefault(path, []).append(e.node)
    for path in roster.SIMULATION_SECTIONS:
        users.setdefault(path, []).append('p3at sim')
    lines = []
    for path, nodes in users.items():
        cls = roster.load(path)
        who = ('every node' if set(roster.node_names()) <= set(nodes)
               else ', '.join(f'`{n}`' for n in nodes))
        lines += [f'#### `{cls.__name__}` ({who})', '',
                  '| parameter | default | allowed | meaning |', '|---|---|---|---|']
        for spec in param_specs(cls):
            default = spec.default if spec.default != () else '[]'
            if isinstance(default, tuple):
                default = '[' + ', '.join(f'{v:g}' if isinstance(v, float) else str(v)
                                          for v in default) + ']'
            fixed = '' if spec.runtime else ' (fixed while running)'
            lines.append(f'| `{spec.ros_name}` | `{default}` | {spec.range_text()}{fixed} | '
                         f'{spec.description} |')
        lines.append('')
    return '\n'.join(lines)


if __name__ == '__main__':
    print(parameter_tables())
