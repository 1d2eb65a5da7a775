"""vr_uav_sim: the truth. Rigid-body plant, uncertainty profiles, actuators, wind, sensors.

Core modules import numpy/scipy only; node modules (`*_node.py`) wire them to rclpy.
"""
