<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sculpt_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of the real cell: real_cell.launch.xml, the cell's config/ (cell.yaml, node parameters, goals, policy presets, Fast DDS profile), the bringup command that runs launch XML without ros2 launch, and the live web view.</description>
  <maintainer email="sculptdiff-cell@example.org">SculptDiff cell developers</maintainer>
  <license>MIT</license>

  <exec_depend>ros2launch</exec_depend>
  <exec_depend>rviz2</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sculpt_msgs</exec_depend>
  <exec_depend>sculpt_msgs_py</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-viser-pip</exec_depend>
  <exec_depend>sculpt_core</exec_depend>
  <exec_depend>sculpt_perception</exec_depend>
  <exec_depend>sculpt_policy</exec_depend>
  <exec_depend>sculpt_robot</exec_depend>
  <exec_depend>realsense2_camera</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-selenium-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
