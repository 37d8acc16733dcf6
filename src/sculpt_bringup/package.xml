<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sculpt_bringup</name>
  <version>0.1.0</version>
  <description>Launch files of the cell (ros2 launch sculpt_bringup sim_cell.launch.xml, real_cell.launch.xml, franky_sim_cell.launch.xml); the bringup command runs the same files.</description>
  <maintainer email="sculptdiff-cell@example.org">SculptDiff cell developers</maintainer>
  <license>MIT</license>

  <exec_depend>ros2launch</exec_depend>
  <exec_depend>sculpt_msgs_py</exec_depend>
  <exec_depend>sculpt_perception</exec_depend>
  <exec_depend>sculpt_policy</exec_depend>
  <exec_depend>sculpt_robot</exec_depend>
  <exec_depend>sculpt_sim</exec_depend>
  <exec_depend>realsense2_camera</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
