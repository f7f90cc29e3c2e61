<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>triflex_agents</name>
  <version>0.1.0</version>
  <description>Agents of the flexible triangular formation controller (Garcia de Marina, Sun, Cao, Anderson, IFAC 2017): the agent node and the relay to a robot base (the laws are in triflex_core).</description>
  <maintainer email="triflex@example.com">triflex developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>triflex_core</exec_depend>
  <exec_depend>triflex_ros</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
