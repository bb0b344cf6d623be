"""
The rclpy nodes: thin glue around the core objects (the only place that imports rclpy).

ROS 2 installed from PyPI wheels puts its ament index (message definitions and package
shares) under the virtual environment, and nothing sets ``AMENT_PREFIX_PATH`` to it; a ROS
install sets it when sourced.  When it is unset and the running environment has an ament
index, the nodes use that one.
"""

import os
import sys

if 'AMENT_PREFIX_PATH' not in os.environ and os.path.isdir(
        os.path.join(sys.prefix, 'share', 'ament_index')):
    os.environ['AMENT_PREFIX_PATH'] = sys.prefix
