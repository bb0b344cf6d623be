"""
Run ``launch/p3at_nmpc.launch.py`` without ROS 2's ``launch``: stand-in modules that record.

``launch`` and ``launch_ros`` are not on PyPI, so the launch file cannot run as ``ros2 launch``
runs it.  :func:`launch_description` executes it with stand-ins for them (and for the ament
index, where this package is not installed) in ``sys.modules``; each stand-in action keeps
the arguments it was built with, so that a test reads what the file declares and starts
instead of parsing its source.
"""

from __future__ import annotations

from contextlib import contextmanager
import importlib.util
from pathlib import Path
import sys
import types
from typing import Any, Iterator

from support.paths import ROOT

LAUNCH_FILE = ROOT / 'launch' / 'p3at_nmpc.launch.py'
#: What the stand-in ament index answers for this package's share directory.
SHARE = '/opt/stub/share/p3at_nmpc'


class Recorded:
    """An object built by the launch file: the positional and keyword arguments it got."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        """Keep the arguments."""
        self.args = args
        self.kwargs = kwargs

    def __repr__(self) -> str:
        """Show the class and the arguments."""
        return f'{type(self).__name__}({self.args!r}, {self.kwargs!r})'


class LaunchDescription(Recorded):
    """launch.LaunchDescription."""

    @property
    def entities(self) -> list[Any]:
        """Return what the description holds."""
        return list(self.args[0])


class DeclareLaunchArgument(Recorded):
    """launch.actions.DeclareLaunchArgument."""

    @property
    def name(self) -> str:
        """Return the argument's name."""
        return self.args[0]


class IfCondition(Recorded):
    """launch.conditions.IfCondition."""


class LaunchConfiguration(Recorded):
    """launch.substitutions.LaunchConfiguration."""


class PythonExpression(Recorded):
    """launch.substitutions.PythonExpression."""


class Node(Recorded):
    """launch_ros.actions.Node."""


def _module(name: str, **attributes: Any) -> types.ModuleType:
    module = types.ModuleType(name)
    module.__dict__.update(attributes)
    return module


def _packages() -> types.ModuleType:
    def get_package_share_directory(package: str) -> str:
        assert package == 'p3at_nmpc', package
        return SHARE
    return _module('ament_index_python.packages',
                   get_package_share_directory=get_package_share_directory)


@contextmanager
def stub_modules() -> Iterator[None]:
    """Put the stand-ins into ``sys.modules`` for the block; restore what was there."""
    stubs = {
        'launch': _module('launch', LaunchDescription=LaunchDescription),
        'launch.actions': _module('launch.actions', DeclareLaunchArgument=DeclareLaunchArgument),
        'launch.conditions': _module('launch.conditions', IfCondition=IfCondition),
        'launch.substitutions': _module('launch.substitutions',
                                        LaunchConfiguration=LaunchConfiguration,
                                        PythonExpression=PythonExpression),
        'launch_ros': _module('launch_ros'),
        'launch_ros.actions': _module('launch_ros.actions', Node=Node),
        'ament_index_python.packages': _packages(),
    }
    saved = {name: sys.modules.get(name) for name in stubs}
    sys.modules.update(stubs)
    try:
        yield
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module


def launch_description(path: Path = LAUNCH_FILE) -> LaunchDescription:
    """Execute the launch file with the stand-ins; return the description it generates."""
    with stub_modules():
        spec = importlib.util.spec_from_file_location('p3at_nmpc_launch_file', path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module.generate_launch_description()


def arguments(description: LaunchDescription) -> dict[str, DeclareLaunchArgument]:
    """Return the launch arguments declared, by name."""
    return {e.name: e for e in description.entities if isinstance(e, DeclareLaunchArgument)}


def nodes(description: LaunchDescription) -> list[Node]:
    """Return the nodes the description starts (some only under a condition)."""
    return [e for e in description.entities if isinstance(e, Node)]


def chosen_key(node: Node) -> tuple[str, str] | None:
    """
    Return ``(launch argument, value)`` under which ``node`` starts, None if unconditional.

    A chosen node's condition is ``IfCondition(PythonExpression(["'", LaunchConfiguration(
    ARGUMENT), "' == 'KEY'"]))``; a condition on a bare launch argument (``record``) gives
    ``(ARGUMENT, 'true')``.
    """
    condition = node.kwargs.get('condition')
    if condition is None:
        return None
    inner = condition.args[0]
    if isinstance(inner, LaunchConfiguration):
        return inner.args[0], 'true'
    quote, configuration, comparison = inner.args[0]
    assert quote == "'" and isinstance(configuration, LaunchConfiguration), inner
    prefix = "' == '"
    assert comparison.startswith(prefix) and comparison.endswith("'"), comparison
    return configuration.args[0], comparison[len(prefix):-1]
