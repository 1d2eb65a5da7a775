<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vr_uav_control</name>
  <version>0.1.0</version>
  <description>Adaptive robust constraint-following control (ARCFC) of vector-rotor UAVs
    (Zhou et al., Appl. Mech. 2026, 7(2), 46): plant, wind, controller, allocator,
    setpoint manager and MCAP recorder as rclpy nodes over ROS-free numpy cores.</description>
  <maintainer email="maintainers@vr-uav.invalid">vr_uav maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/sim.launch.py only (ros2 launch); the pip path does not need them. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- MCAP bags also need the PyPI package mcap (>= 1.1). We know of no rosdep key for it,
       so it is not listed as one (a wrong key breaks rosdep install); setup.py
       install_requires installs it, and `pip install mcap` does on a colcon install. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
