<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>triflex_bringup</name>
  <version>0.1.0</version>
  <description>Bringing up a triflex formation: launch files, scenarios, RViz and Foxglove configs, and the user's commands (run, node, replay, view, check, certs).</description>
  <maintainer email="triflex@example.com">triflex developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>triflex_core</exec_depend>
  <exec_depend>triflex_ros</exec_depend>
  <exec_depend>triflex_agents</exec_depend>
  <exec_depend>triflex_sim</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
