<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>moma_common</name>
  <version>0.1.0</version>
  <description>Shared ROS plumbing of the MOMA stack: topic names, QoS profiles, diagnostics, spinning</description>
  <maintainer email="dev@moma.local">MOMA developers</maintainer>
  <license>Apache-2.0</license>
  <!-- pip keys and moma_ac: ros_ws/rosdep.yaml (docs/ros.md, *Building*) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>moma_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>moma_ac</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
