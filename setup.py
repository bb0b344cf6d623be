"""ament_python set-up of p3at_nmpc (console scripts land in lib/p3at_nmpc for ros2 run)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'p3at_nmpc'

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
        # One per node of app/roster.py; test/lint/test_layout.py fails if the two differ.
        'console_scripts': [
            'plant_node = p3at_nmpc.ros.plant_node:main',
            'ekf_node = p3at_nmpc.ros.ekf_node:main',
            'mhe_node = p3at_nmpc.ros.mhe_node:main',
            'nmpc_node = p3at_nmpc.ros.nmpc_node:main',
            'dfl_node = p3at_nmpc.ros.dfl_node:main',
            'hybrid_node = p3at_nmpc.ros.hybrid_node:main',
            'recorder_node = p3at_nmpc.ros.recorder_node:main',
            'p3at = p3at_nmpc.app.cli:main',
        ],
    },
)
