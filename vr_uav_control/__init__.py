"""vr_uav_control: ARCFC, CFC and SMC for vector-rotor UAVs, allocation and references.

Core modules (no ROS imports): kinematics, model, controllers, allocator, reference,
scenario, metrics. Node modules (`*_node.py`) wire them to rclpy.
"""
