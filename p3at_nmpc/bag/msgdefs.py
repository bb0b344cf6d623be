"""
Message definitions and type hashes of installed ROS interfaces, as rosbag2 stores them.

rosbag2 stores, per message type, the root ``.msg`` text followed by the text of every type it
depends on (recursively, each once, in sorted order), each after a line of 80 ``=`` and a
``MSG: pkg/Type`` line.  The RIHS01 type hash comes from the ``<Type>.json`` that rosidl
installs beside the ``.msg``.  The files are found through the ament index (which needs
``AMENT_PREFIX_PATH``).
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import json
import os
import re

from ament_index_python.packages import get_package_share_directory

__all__ = ['MessageDefinition', 'MessageDefinitionError', 'message_definition']

SEPARATOR = '=' * 80 + '\n'
_NAME = r'[A-Za-z][A-Za-z0-9_]*'
_TYPE_NAME = re.compile(rf'({_NAME})/({_NAME})/({_NAME})')
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})
_MAX_DEPTH = 50


class MessageDefinitionError(LookupError):
    """A message type whose definition cannot be found or read; the message is one line."""


@dataclass(frozen=True)
class MessageDefinition:
    """What a bag stores about a message type besides its name."""

    type_name: str  # 'pkg/msg/Type'
    text: str       # the concatenated definition (schema data)
    type_hash: str  # 'RIHS01_...'
    encoding: str = 'ros2msg'


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> MessageDefinition:
    """Return the definition and RIHS01 hash of ``type_name`` (``pkg/msg/Type``), cached."""
    match = _TYPE_NAME.fullmatch(type_name)
    if match is None:
        raise MessageDefinitionError(f'not a message type name: {type_name!r} '
                                     '(expected pkg/msg/Type)')
    package, kind, name = match.groups()
    return MessageDefinition(
        type_name=type_name,
        text=_full_text(package, kind, name),
        type_hash=_type_hash(type_name, _interface_path(package, kind, name, '.json')))


def _full_text(package: str, kind: str, name: str) -> str:
    """Concatenate the root text and its dependencies exactly as rosbag2's recorder does."""
    seen: set[str] = set()

    def append(package: str, kind: str, name: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(f'{package}/{kind}/{name}: dependencies nest deeper '
                                         f'than {_MAX_DEPTH}')
        text = _read_text(_interface_path(package, kind, name, '.msg'))
        for dependency in sorted(_dependencies(text, package)):
            if dependency not in seen:
                seen.add(dependency)
                dep_package, dep_name = dependency.split('/')
                text += (f'\n{SEPARATOR}MSG: {dependency}\n'
                         + append(dep_package, 'msg', dep_name, depth - 1))
        return text

    return append(package, kind, name, _MAX_DEPTH)


def _dependencies(text: str, package: str) -> set[str]:
    """Return the ``pkg/Type`` names of the non-primitive field types of a ``.msg`` text."""
    found = set()
    for line in text.splitlines():
        tokens = line.split('#', 1)[0].split()
        if len(tokens) < 2:
            continue
        field_type = re.split(r'[\[<]', tokens[0], maxsplit=1)[0]
        if field_type in _PRIMITIVES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return found


def _interface_path(package: str, kind: str, name: str, suffix: str) -> str:
    try:
        share = get_package_share_directory(package)
    except (LookupError, OSError) as err:  # PackageNotFoundError is a KeyError
        raise MessageDefinitionError(
            f'interface package {package!r} not found ({err}); is AMENT_PREFIX_PATH set?'
        ) from None
    return os.path.join(share, kind, name + suffix)


def _read_text(path: str) -> str:
    try:
        with open(path, encoding='utf-8') as f:
            return f.read()
    except OSError as err:
        raise MessageDefinitionError(f'cannot read message definition {path}: '
                                     f'{err.strerror}') from None


def _type_hash(type_name: str, json_path: str) -> str:
    try:
        hashes = json.loads(_read_text(json_path))['type_hashes']
        return next(h['hash_string'] for h in hashes if h['type_name'] == type_name)
    except (ValueError, KeyError, TypeError, StopIteration):
        raise MessageDefinitionError(f'{json_path} holds no type hash for {type_name}') from None
