"""
Read the nodes' ROS parameter files without ROS, as rcl reads them, and refuse hostile ones.

A parameter file has sections keyed by node name patterns (``/**``, ``/**/nmpc_controller``,
``nmpc_controller``, ``/robot1/nmpc_controller``), each with ``ros__parameters``.  Nested
mappings flatten to dotted names, as rcl does.  For one node, the matching sections are
merged in file order with later files winning, as rcl does for ``--params-file`` options.

Scalars are typed as rcl's parser types them (``get_value`` in rcl_yaml_param_parser), not
as PyYAML's YAML 1.1 does: an unquoted ``Y``/``yes``/``true``/``on`` (and their capitalised
forms) is true, ``N``/``no``/``false``/``off`` false; then C's ``strtol`` (base 0: ``+1``,
``0x1f``, ``010`` is octal 8) gives an integer, then ``strtod`` a float (``1e-3``, ``1E5``,
``.5``, ``inf``, ``nan``, ``.inf``), out of range is neither; anything else, and every quoted
scalar, is a string.  So ``--set dt=1e-3`` and ``dt: 1e-3`` in a file mean what the nodes
read.

Every reader of a parameter file goes through :func:`read_parameter_file` first (the nodes in
``run_node`` before rcl sees the file, ``p3at launch``, ``sim`` and ``compare`` through
:func:`load_parameters`), and every ``--set`` or ``-p`` value through
:func:`check_yaml_text`.  They refuse, on one line naming the file, the limit and the line
and column, within a fraction of a second: a file over :data:`LIMITS` (size, nesting, keys,
list length, scalars), an alias (rcl refuses them too: "Will not support aliasing"; a
"billion laughs" file needs them), more than one document, and text that is not UTF-8 (with
the byte offset of the first bad byte).  rcl's own parser would take minutes on such files
inside ``rclpy.init``, or PyYAML would recurse or expand aliases without bound.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
import re
import sys
from typing import Any, Iterable, Mapping, Sequence

import yaml

from ..config import ConfigError

__all__ = ['Limits', 'LIMITS', 'check_ros_arguments', 'check_yaml_text', 'load_parameters',
           'load_yaml', 'read_text_file',
           'parse_assignment', 'rcl_scalar', 'read_parameter_file', 'RclDumper']

_BASE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


@dataclass(frozen=True)
class Limits:
    """
    What a parameter file or a ``--set`` value may hold.

    Generous for real use: ``config/p3at.yaml`` is 6 kB with 5 levels, 80 keys and 150
    scalars; 10,000 waypoints fit.  At the limits, the check takes 0.1 s and loading 0.3 s
    on the 2-core test machine.
    """

    max_bytes: int = 1 << 20       # 1 MiB
    max_depth: int = 16            # nested mappings and lists
    max_keys: int = 2_000          # mapping keys in the whole file
    max_list_length: int = 10_000  # elements of one list
    max_scalars: int = 40_000      # values and keys in the whole file


LIMITS = Limits()

_TRUE = frozenset('Y y yes Yes YES true True TRUE on On ON'.split())
_FALSE = frozenset('N n no No NO false False FALSE off Off OFF'.split())
_YAML_INF_NAN = frozenset(f'{s}{w}' for w in ('.inf', '.Inf', '.INF') for s in ('', '+', '-')) \
    | {'.nan', '.NaN', '.NAN'}
_SPACE = r'[ \t\n\v\f\r]*'
_C_INTEGER = re.compile(_SPACE + r'([+-]?)(?:0[xX]([0-9a-fA-F]+)|(0[0-7]*)|([1-9][0-9]*))')
_C_DOUBLE = re.compile(
    _SPACE + r'[+-]?(?:0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?'
    r'|(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?'
    r'|[iI][nN][fF](?:[iI][nN][iI][tT][yY])?|[nN][aA][nN](?:\([0-9A-Za-z_]*\))?)')
_INT64 = 2**63


def rcl_scalar(text: str) -> bool | int | float | str:
    """Return an unquoted YAML scalar typed as rcl types it (see the module docstring)."""
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    match = _C_INTEGER.fullmatch(text)
    if match:
        sign, hexa, octal, decimal = match.groups()
        digits, base = (hexa, 16) if hexa else (octal, 8) if octal else (decimal, 10)
        digits = digits.lstrip('0') or '0'
        if len(digits) <= 22:  # else beyond int64 anyway (and beyond int()'s digit limit)
            value = int(digits, base) * (-1 if sign == '-' else 1)
            if -_INT64 <= value < _INT64:
                return value
    if text in _YAML_INF_NAN:
        return float(text.replace('.', ''))
    if _C_DOUBLE.fullmatch(text):
        return _strtod(text.strip())
    return text


def _strtod(text: str) -> float | str:
    """Return C's strtod of a matching text, or the text where strtod reports ERANGE."""
    body = text.lstrip('+-').lower()
    if body.startswith('nan'):
        return math.nan
    value = float.fromhex(text) if body.startswith('0x') else float(text)
    if math.isinf(value) and not body.startswith('inf'):
        return text  # overflow
    if value == 0.0 and re.search(r'[1-9a-f]', body.split('p')[0] if 'x' in body
                                  else body.split('e')[0]):
        return text  # underflow to zero
    if 0.0 < abs(value) < sys.float_info.min:
        return text  # underflow to a subnormal (glibc sets ERANGE)
    return value


class _RclLoader(_BASE_LOADER):
    """A YAML loader whose scalars are typed as rcl types them and whose keys stay text."""

    yaml_implicit_resolvers: dict = {}  # every plain scalar resolves to str, typed below

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict[str, Any]:
        """Build a mapping whose keys are their text, as rcl reads names."""
        if not isinstance(node, yaml.MappingNode):
            raise yaml.constructor.ConstructorError(
                None, None, f'expected a mapping, found {node.id}', node.start_mark)
        mapping = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise yaml.constructor.ConstructorError(
                    None, None, 'a key must be a name, not a list or mapping',
                    key_node.start_mark)
            mapping[key_node.value] = self.construct_object(value_node, deep=deep)
        return mapping


def _construct_scalar(loader: _RclLoader, node: yaml.ScalarNode) -> Any:
    text = loader.construct_scalar(node)
    if node.style in ("'", '"'):
        return text
    return None if text == '' else rcl_scalar(text)


_RclLoader.add_constructor('tag:yaml.org,2002:str', _construct_scalar)


class RclDumper(yaml.SafeDumper):
    """
    A YAML dumper whose output rcl reads back as the same values.

    It writes no aliases, and quotes a string that rcl would type (``y``, ``1e-3``, ``010``).
    """

    def ignore_aliases(self, data: Any) -> bool:
        """Write repeated values out: rcl refuses aliases."""
        return True


def _represent_str(dumper: RclDumper, value: str) -> yaml.ScalarNode:
    style = "'" if value and not isinstance(rcl_scalar(value), str) else None
    return dumper.represent_scalar('tag:yaml.org,2002:str', value, style=style)


RclDumper.add_representer(str, _represent_str)


def _where(source: str, mark: Any) -> str:
    """Return ``SOURCE:LINE:COLUMN``, or ``line L, column C`` for a text without a source."""
    if mark is None:
        return source or 'somewhere'
    if not source:
        return f'line {mark.line + 1}, column {mark.column + 1}'
    return f'{source}:{mark.line + 1}:{mark.column + 1}'


def check_yaml_text(text: str, source: str, limits: Limits = LIMITS) -> None:
    """
    Refuse YAML text beyond ``limits``, with an alias, or with several documents.

    Scans the parser's events and stops at the first excess, so that even a hostile text is
    refused at once; raises :class:`ConfigError` with one line: ``SOURCE:LINE:COLUMN: ...``
    (``line L, column C: ...`` when ``source`` is empty).
    """
    depth = keys = scalars = documents = 0
    lengths: list[int] = []   # items so far in each open collection
    is_map: list[bool] = []
    try:
        for event in yaml.parse(text, Loader=_BASE_LOADER):
            where = _where(source, event.start_mark)
            if isinstance(event, yaml.AliasEvent):
                raise ConfigError(f'{where}: an alias (*{event.anchor}) is not allowed: rcl '
                                  'does not support aliases; write the value out')
            if isinstance(event, yaml.DocumentStartEvent):
                documents += 1
                if documents > 1:
                    raise ConfigError(f'{where}: a second YAML document: a parameter file '
                                      'holds one')
            if isinstance(event, (yaml.ScalarEvent, yaml.CollectionStartEvent)) and lengths:
                lengths[-1] += 1
                if is_map[-1] and lengths[-1] % 2:
                    keys += 1
                    if keys > limits.max_keys:
                        raise ConfigError(f'{where}: more than {limits.max_keys} keys (the '
                                          'limit of a parameter file)')
                elif not is_map[-1] and lengths[-1] > limits.max_list_length:
                    raise ConfigError(f'{where}: a list of more than '
                                      f'{limits.max_list_length} elements (the limit)')
            if isinstance(event, yaml.ScalarEvent):
                scalars += 1
                if scalars > limits.max_scalars:
                    raise ConfigError(f'{where}: more than {limits.max_scalars} values (the '
                                      'limit of a parameter file)')
            elif isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > limits.max_depth:
                    raise ConfigError(f'{where}: nested deeper than {limits.max_depth} '
                                      'levels (the limit of a parameter file)')
                lengths.append(0)
                is_map.append(isinstance(event, yaml.MappingStartEvent))
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
                lengths.pop()
                is_map.pop()
    except yaml.YAMLError as err:
        raise ConfigError(_yaml_error(err, source, limits)) from None


def _yaml_error(err: yaml.YAMLError, source: str, limits: Limits = LIMITS) -> str:
    """Return a PyYAML error (its message spans lines) as one line with its position."""
    if isinstance(err, yaml.MarkedYAMLError):
        where = _where(source, err.problem_mark or err.context_mark)
        reason = ' '.join(str(err.problem or err.context or 'unreadable').split())
        if 'nesting depth' in reason:  # libyaml's own limit (1000), met while scanning ahead
            return f'{where}: nested deeper than {limits.max_depth} levels (the limit)'
        return f'{where}: not YAML: {reason}'
    return f'{source or "value"}: not YAML: {" ".join(str(err).split())}'


def read_text_file(path: str | os.PathLike[str], kind: str = 'parameter file',
                   limits: Limits = LIMITS) -> str:
    """
    Return the UTF-8 text of a ``kind`` of file (a byte order mark dropped).

    Raises :class:`ConfigError` with one line: the file cannot be read, is larger than
    ``limits.max_bytes`` (known from its size, before reading it), or is not UTF-8 (line,
    column and byte offset of the first bad byte).
    """
    source = os.fspath(path)
    try:
        with open(source, 'rb') as f:
            size = os.fstat(f.fileno()).st_size
            if size > limits.max_bytes:
                raise ConfigError(f'{source}: {size} bytes is over the limit of '
                                  f'{limits.max_bytes} bytes for a {kind}')
            data = f.read(limits.max_bytes + 1)
    except OSError as err:
        raise ConfigError(f'cannot read {kind} {source}: {err.strerror or err}') from None
    if len(data) > limits.max_bytes:  # a file that grew, or a pipe
        raise ConfigError(f'{source}: over the limit of {limits.max_bytes} bytes for a {kind}')
    try:
        return data.decode('utf-8-sig')
    except UnicodeDecodeError as err:
        line = data.count(b'\n', 0, err.start) + 1
        column = err.start - (data.rfind(b'\n', 0, err.start) + 1) + 1
        raise ConfigError(f'{source}:{line}:{column}: not UTF-8: byte 0x{data[err.start]:02x} '
                          f'at offset {err.start}') from None


def read_parameter_file(path: str | os.PathLike[str], limits: Limits = LIMITS) -> str:
    """Return the text of a parameter file (:func:`read_text_file`) once it passed the check."""
    text = read_text_file(path, 'parameter file', limits)
    check_yaml_text(text, os.fspath(path), limits)
    return text


def load_yaml(text: str, source: str) -> Any:
    """Return checked YAML text as rcl reads it (ConfigError with one line)."""
    try:
        return yaml.load(text, Loader=_RclLoader)
    except yaml.YAMLError as err:
        raise ConfigError(_yaml_error(err, source)) from None


def check_ros_arguments(args: Iterable[str]) -> None:
    """
    Check what rcl would parse from a command line, before ``rclpy.init`` parses it.

    Every ``--params-file FILE`` goes through :func:`read_parameter_file` and every
    ``-p``/``--param NAME:=VALUE`` value through :func:`check_yaml_text` (ConfigError).
    """
    args = list(args)
    inside = False
    for i, arg in enumerate(args):
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and i + 1 < len(args):
            if arg == '--params-file':
                read_parameter_file(args[i + 1])
            elif arg in ('-p', '--param'):
                name, _, value = args[i + 1].partition(':=')
                check_yaml_text(value, f'-p {name}')


def _flatten(values: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _matches(pattern: str, fqn: str) -> bool:
    """
    Return whether a YAML section key applies to the node with fully qualified name ``fqn``.

    As rcl reads it: a key without a leading ``/`` is absolute all the same (``q`` is
    ``/q``, the root namespace's); ``*`` stands for one name, ``**`` for any number of them.
    """
    tokens = pattern.strip('/').split('/')
    regex = ''.join('(?:/[^/]+)*' if t == '**' else '/' + re.escape(t).replace(r'\*', '[^/]*')
                    for t in tokens)
    return bool(re.fullmatch(regex, fqn))


def load_parameters(paths: Sequence[str | os.PathLike], node_name: str,
                    namespace: str = '/',
                    overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """
    Return the parameter values that node ``node_name`` in ``namespace`` would receive.

    ``overrides`` (e.g. from ``--set name=value``) win over every file.  An empty list is
    kept: rcl passes it as "not set", which replaces the declared default, so that
    ``obstacles.x: []`` means no obstacle (docs/design.md, section 5).  A file that cannot be
    read or fails the checks raises :class:`ConfigError` (one line).
    """
    fqn = '/' + '/'.join(p for p in (namespace.strip('/'), node_name) if p)
    values: dict[str, Any] = {}
    for path in paths:
        document = load_yaml(read_parameter_file(path), os.fspath(path)) or {}
        if not isinstance(document, Mapping):
            raise ConfigError(f'{path}: a parameter file must be a mapping of node names')
        generic = [k for k in document if '*' in str(k)]
        specific = [k for k in document if '*' not in str(k)]
        for key in generic + specific:  # a node's own section wins over wildcards
            section = document[key]
            if not _matches(str(key), fqn):
                continue
            if not isinstance(section, Mapping) or 'ros__parameters' not in section:
                raise ConfigError(f"{path}: section '{key}' lacks 'ros__parameters'")
            parameters = section['ros__parameters'] or {}
            if not isinstance(parameters, Mapping):
                raise ConfigError(f"{path}: 'ros__parameters' of section '{key}' must be a "
                                  'mapping of parameter names')
            values.update(_flatten(parameters))
    values.update(overrides or {})
    return values


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse ``NAME=VALUE`` (VALUE in YAML syntax, typed as rcl types it: ``1e-3``, ``[1, 2]``)."""
    name, sep, value = text.partition('=')
    if not sep or not name.strip() or not name.strip().isprintable():
        raise ConfigError(f'expected NAME=VALUE, got {text!r}')
    name = name.strip()
    try:
        check_yaml_text(value, '')
        return name, load_yaml(value, '')
    except ConfigError as err:
        reason = str(err)
    shown = repr(value[:40]) + ('...' if len(value) > 40 else '')
    raise ConfigError(f"cannot read the value of '{name}' ({shown}): {reason}")
