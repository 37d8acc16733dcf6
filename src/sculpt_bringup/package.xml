<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sculpt_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of the real cell: real_cell.launch.xml, the cell's config/ (cell.yaml, node parameters, goals, policy presets, Fast DDS profile), and the bringup command that runs launch XML without ros2 launch.</description>
  <maintainer email="sculptdiff-cell@example.org">SculptDiff cell developers</maintainer>
  <license>MIT</license>

  <exec_depend>ros2launch</exec_depend>
  <exec_depend>sculpt_core</exec_depend>
  <exec_depend>sculpt_perception</exec_depend>
  <exec_depend>sculpt_policy</exec_depend>
  <exec_depend>sculpt_robot</exec_depend>
  <exec_depend>realsense2_camera</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
