"""vr_uav_msgs_py: topic names, QoS, frames, joint names and message <-> numpy conversions.

The one place that knows the wire format; it imports the standard ROS message packages.
"""
