<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sculpt_sim</name>
  <version>0.1.0</version>
  <description>The simulated cell: MPM and voxel clay, the simulated arm, camera streams and replay, the fake_hardware and franky_sim nodes, the scripted expert and teaching operator, demonstration generation; the sim_cell and franky_sim_cell launch files.</description>
  <maintainer email="sculptdiff-cell@example.org">SculptDiff cell developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sculpt_msgs</exec_depend>
  <exec_depend>sculpt_msgs_py</exec_depend>
  <exec_depend>sculpt_core</exec_depend>
  <exec_depend>sculpt_perception</exec_depend>
  <exec_depend>sculpt_robot</exec_depend>
  <exec_depend>sculpt_policy</exec_depend>
  <exec_depend>sculpt_bringup</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rviz2</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-taichi-pip</exec_depend>
  <exec_depend>python3-franky-sim-pip</exec_depend>
  <exec_depend>python3-ray-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
