"""
Build the package with colcon in a scratch workspace, as a ROS user would, and run a script.

The package (its manifest, set-up files, resources, configuration, launch files and Python
package, without caches or build output) is copied to ``ws/src/p3at_nmpc``; ``colcon build``
runs with this interpreter's colcon.  The test then checks what ``ros2 run`` and
``ament_index`` rely on, and starts the installed ``plant_node`` with a bad parameter, which
must stop it with status 2 and one line naming the parameter (no DDS traffic is needed).
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys

from p3at_nmpc.app import roster
import pytest
from support.paths import ROOT as PACKAGE_ROOT

PACKAGE = 'p3at_nmpc'
#: The console scripts: one per node of the roster, and the ``p3at`` command.
EXECUTABLES = tuple(e.executable for e in roster.ROSTER) + (roster.CLI[0],)
COPIED_FILES = ('package.xml', 'setup.py', 'setup.cfg')
COPIED_DIRS = ('resource', 'config', 'launch', PACKAGE)
IGNORED = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info', '.*')

pytestmark = pytest.mark.slow


def copy_package(destination: Path) -> None:
    """Copy the package's source files (not caches or build output) to ``destination``."""
    destination.mkdir(parents=True)
    for name in COPIED_FILES:
        shutil.copy2(PACKAGE_ROOT / name, destination / name)
    for name in COPIED_DIRS:
        if (PACKAGE_ROOT / name).is_dir():
            shutil.copytree(PACKAGE_ROOT / name, destination / name, ignore=IGNORED)


def colcon_env(tmp: Path) -> dict[str, str]:
    """Return the environment of a build: this venv's tools, no user colcon defaults."""
    env = dict(os.environ)
    venv = Path(sys.prefix)
    env['PATH'] = f'{venv / "bin"}{os.pathsep}{env.get("PATH", "")}'
    env['AMENT_PREFIX_PATH'] = env.get('AMENT_PREFIX_PATH') or str(venv)
    env['COLCON_HOME'] = str(tmp / 'colcon_home')
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.pop('COLCON_DEFAULTS_FILE', None)
    env.pop('PYTHONPATH', None)
    return env


def installed_env(env: dict[str, str], prefix: Path) -> dict[str, str]:
    """Return ``env`` as ``install/setup.bash`` would leave it for this one package."""
    site = prefix / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}' / \
        'site-packages'
    env = dict(env)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(prefix), env['AMENT_PREFIX_PATH']])
    env['PYTHONPATH'] = str(site)
    env['PATH'] = os.pathsep.join([str(prefix / 'bin'), env['PATH']])
    return env


@pytest.fixture(scope='module')
def workspace(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """Build the package once in a scratch workspace; return the install prefix and env."""
    tmp = tmp_path_factory.mktemp('colcon')
    ws = tmp / 'ws'
    copy_package(ws / 'src' / PACKAGE)
    env = colcon_env(tmp)
    colcon = shutil.which('colcon', path=env['PATH'])
    assert colcon is not None, 'colcon is not installed in this environment'
    build = subprocess.run([colcon, 'build', '--base-paths', 'src',
                            '--event-handlers', 'console_cohesion+'],
                           cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, f'colcon build failed:\n{build.stdout}\n{build.stderr}'
    prefix = ws / 'install' / PACKAGE
    return prefix, installed_env(env, prefix)


def test_build_uses_a_setuptools_colcon_supports():
    import setuptools
    assert int(setuptools.__version__.split('.')[0]) < 80, (
        'colcon-core needs setuptools < 80 (with 80 and later its symlink install falls back '
        'to a copy, silently)')


@pytest.mark.parametrize('name', EXECUTABLES)
def test_executable_lands_where_ros2_run_looks(workspace, name):
    prefix, _ = workspace
    script = prefix / 'lib' / PACKAGE / name
    assert script.is_file(), f'{script} missing'
    assert os.access(script, os.X_OK)
    shebang = script.read_text().splitlines()[0]
    assert shebang.startswith('#!'), shebang
    interpreter = Path(shebang[2:].split()[0])
    assert interpreter.resolve() == Path(sys.executable).resolve(), (
        f"{name} runs {interpreter}, not this venv's python")


def test_package_is_registered_in_the_ament_index(workspace):
    prefix, env = workspace
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert marker.is_file()
    lookup = subprocess.run(
        [sys.executable, '-c', 'from ament_index_python.packages import '
         f'get_package_share_directory as g; print(g("{PACKAGE}"))'],
        env=env, cwd=prefix, capture_output=True, text=True, timeout=60)
    assert lookup.returncode == 0, lookup.stderr
    assert Path(lookup.stdout.strip()) == prefix / 'share' / PACKAGE


def test_manifest_parameter_and_launch_files_are_installed(workspace):
    prefix, _ = workspace
    assert (prefix / 'share' / PACKAGE / 'package.xml').is_file()
    assert (prefix / 'share' / PACKAGE / 'config' / 'p3at.yaml').is_file()
    assert (prefix / 'share' / PACKAGE / 'launch' / 'p3at_nmpc.launch.py').is_file()


def test_installed_package_is_the_one_imported(workspace):
    prefix, env = workspace
    where = subprocess.run([sys.executable, '-c', f'import {PACKAGE}; print({PACKAGE}.__file__)'],
                           env=env, cwd=prefix, capture_output=True, text=True, timeout=60)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(prefix)


def test_installed_plant_node_refuses_a_bad_parameter_in_one_line(workspace):
    prefix, env = workspace
    node = subprocess.run([str(prefix / 'lib' / PACKAGE / 'plant_node'),
                           '--ros-args', '-p', 'dt:=-1.0'],
                          env=env, cwd=prefix, capture_output=True, text=True, timeout=60)
    assert node.returncode == 2, f'status {node.returncode}:\n{node.stdout}\n{node.stderr}'
    lines = [line for line in (node.stdout + node.stderr).splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert "'dt'" in lines[0]
    assert '-1' in lines[0]
