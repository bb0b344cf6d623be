"""
p3at_nmpc: NMPC tracking control and MHE state estimation for the Pioneer P3-AT.

A reproduction of Jayasiri, Gros & Mann (ACC 2016) as a ROS 2 Jazzy package.  Everything
outside :mod:`p3at_nmpc.ros` is plain Python, numpy and CasADi, and never imports rclpy.
"""

__version__ = '0.1.0'
