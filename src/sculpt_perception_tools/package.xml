<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sculpt_perception_tools</name>
  <version>0.1.0</version>
  <description>Commissioning tools of the cameras: target and ICP calibration (sculpt-calibrate, open3d) and the fusion and camera-rate benchmarks.</description>
  <maintainer email="sculptdiff-cell@example.org">SculptDiff cell developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sculpt_msgs</exec_depend>
  <exec_depend>sculpt_msgs_py</exec_depend>
  <exec_depend>sculpt_core</exec_depend>
  <exec_depend>sculpt_perception</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-open3d-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
