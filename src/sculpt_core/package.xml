<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sculpt_core</name>
  <version>0.1.0</version>
  <description>The ROS-free core of the cell that the robot side and the simulator share: typed cell config and config schema, grasp conventions, the arm port, motion plans and the plan executor, the closed loop and its episodes, metrics, the Prediction protocol, diagnostics, demonstration files (numpy, scipy, PyYAML only).</description>
  <maintainer email="sculptdiff-cell@example.org">SculptDiff cell developers</maintainer>
  <license>MIT</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
