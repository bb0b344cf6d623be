"""
Test-wide settings: DDS discovery stays on this host, and each run gets its own domain.

``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` keeps Fast DDS discovery off the network
(docs/design.md, section 4), and the package's Fast DDS profile (``config/fastdds.xml``) makes
it quick, as ``p3at launch`` does.  A per-process ``ROS_DOMAIN_ID`` keeps concurrent test runs
on one machine from hearing each other's topics; child processes (the nodes under test) inherit
both.

Without ``AMENT_PREFIX_PATH`` the ament index of the running environment is used (the
activated venv's, or the interpreter's own when it holds one, as ``.venv/bin/python -m
pytest`` runs without activation): the bag tests look message definitions up there.
"""

import os
import sys

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE',
                      os.path.join(os.path.dirname(__file__), '..', 'config', 'fastdds.xml'))
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
if 'AMENT_PREFIX_PATH' not in os.environ:
    if os.environ.get('VIRTUAL_ENV'):
        os.environ['AMENT_PREFIX_PATH'] = os.environ['VIRTUAL_ENV']
    elif os.path.isdir(os.path.join(sys.prefix, 'share', 'ament_index')):
        os.environ['AMENT_PREFIX_PATH'] = sys.prefix
