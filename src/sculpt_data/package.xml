<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sculpt_data</name>
  <version>0.1.0</version>
  <description>Dataset tooling: sculpt-dataset (inspect, validate, convert the authors' release and recorded episodes, split).</description>
  <maintainer email="sculptdiff-cell@example.org">SculptDiff cell developers</maintainer>
  <license>MIT</license>

  <exec_depend>sculpt_msgs_py</exec_depend>
  <exec_depend>sculpt_core</exec_depend>
  <exec_depend>sculpt_robot</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
