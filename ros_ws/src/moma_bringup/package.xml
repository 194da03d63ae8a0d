<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>moma_bringup</name>
  <version>0.1.0</version>
  <description>Stack launcher, preference tool and launch files of the MOMA stack</description>
  <maintainer email="dev@moma.local">MOMA developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>moma_interfaces</exec_depend>
  <exec_depend>moma_common</exec_depend>
  <exec_depend>moma_sim</exec_depend>
  <exec_depend>moma_agents</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>moma_ac</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-flask</exec_depend>
  <exec_depend>python3-werkzeug</exec_depend>
  <exec_depend>python3-plotly-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
