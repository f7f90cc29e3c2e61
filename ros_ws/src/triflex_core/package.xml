<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>triflex_core</name>
  <version>0.1.0</version>
  <description>The ROS-free core of triflex: the control laws of Garcia de Marina, Sun, Cao and Anderson (IFAC 2017) in local frames, robot kinematics, the simulated world and its stepping, metrics, the reference model, the studies, parameter specs, and reading and checking scenarios. Imports no rclpy.</description>
  <maintainer email="triflex@example.com">triflex developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
