"""
Read the nodes' ROS parameter files without ROS, for the in-process simulation.

A parameter file has sections keyed by node name patterns (``/**``, ``/**/nmpc_controller``,
``nmpc_controller``, ``/robot1/nmpc_controller``), each with ``ros__parameters``.  Nested
mappings flatten to dotted names, as rcl does.  For one node, the matching sections are
merged in file order with later files winning, as rcl does for ``--params-file`` options.
"""

from __future__ import annotations

import fnmatch
import os
import re
from typing import Any, Mapping, Sequence

import yaml

from ..config import ConfigError

__all__ = ['load_parameters', 'parse_assignment']


def _flatten(values: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _matches(pattern: str, fqn: str, node_name: str) -> bool:
    """Return whether a YAML section key applies to the node with fully qualified name ``fqn``."""
    if pattern == node_name or pattern == fqn:
        return True
    if not pattern.startswith('/'):
        pattern = '/' + pattern
    regex = fnmatch.translate(pattern.replace('/**', '\0')).replace('\0', '(/.*)?')
    return bool(re.fullmatch(regex, fqn))


def load_parameters(paths: Sequence[str | os.PathLike], node_name: str,
                    namespace: str = '/',
                    overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """
    Return the parameter values that node ``node_name`` in ``namespace`` would receive.

    ``overrides`` (e.g. from ``--set name=value``) win over every file.  An empty list is
    kept: rcl passes it as "not set", which replaces the declared default, so that
    ``obstacles.x: []`` means no obstacle (docs/design.md, section 5).
    """
    fqn = '/' + '/'.join(p for p in (namespace.strip('/'), node_name) if p)
    values: dict[str, Any] = {}
    for path in paths:
        with open(path) as f:
            document = yaml.safe_load(f) or {}
        if not isinstance(document, Mapping):
            raise ConfigError(f'{path}: a parameter file must be a mapping of node names')
        generic = [k for k in document if '*' in str(k)]
        specific = [k for k in document if '*' not in str(k)]
        for key in generic + specific:  # a node's own section wins over wildcards
            section = document[key]
            if not _matches(str(key), fqn, node_name):
                continue
            if not isinstance(section, Mapping) or 'ros__parameters' not in section:
                raise ConfigError(f"{path}: section '{key}' lacks 'ros__parameters'")
            values.update(_flatten(section['ros__parameters'] or {}))
    values.update(overrides or {})
    return values


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse ``NAME=VALUE`` (VALUE in YAML syntax: ``0.2``, ``[1, 2]``, ``true``)."""
    name, sep, value = text.partition('=')
    if not sep or not name.strip() or not name.strip().isprintable():
        raise ConfigError(f'expected NAME=VALUE, got {text!r}')
    name = name.strip()
    try:
        return name, yaml.safe_load(value)
    except yaml.MarkedYAMLError as err:  # its message spans lines: keep the problem only
        reason = f'{err.problem or err.context} (column {err.problem_mark.column + 1})' \
            if err.problem_mark else str(err.problem or err.context)
    except (yaml.YAMLError, ValueError) as err:  # ValueError: an int of over 4300 digits
        reason = ' '.join(str(err).split())
    shown = repr(value[:40]) + ('...' if len(value) > 40 else '')
    raise ConfigError(f"cannot read the value of '{name}' ({shown}): {reason}")
