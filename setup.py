"""ament_python set-up of p3at_nmpc (console scripts land in lib/p3at_nmpc for ros2 run)."""

from glob import glob
import importlib.util
import os
import sys

from setuptools import find_packages, setup

PACKAGE = 'p3at_nmpc'


def _roster():
    """Load the package's roster from its file (stdlib only: nothing else is installed yet)."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), PACKAGE, 'app', 'roster.py')
    spec = importlib.util.spec_from_file_location('p3at_nmpc_roster', path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


ROSTER = _roster()

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml') + glob('config/*.xml')),
        (f'share/{PACKAGE}/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='p3at_nmpc developers',
    maintainer_email='dev@p3at-nmpc.invalid',
    description='NMPC tracking and MHE estimation for the Pioneer P3-AT (ROS 2 Jazzy).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{e.executable} = {e.module}:main' for e in ROSTER.ROSTER] +
                           ['{} = {}'.format(*ROSTER.CLI)],
    },
)
