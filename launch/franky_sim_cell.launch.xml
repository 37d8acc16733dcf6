<!-- Rehearsal of the real cell without an arm: the real driver code path (gripper_driver's
     franky backend) drives a simulated Franka (franky_sim: franky-sim's MuJoCo FR3 behind the
     libfranka protocol, on 127.0.0.1), while fake_hardware in follow mode keeps the simulated
     clay and cameras in step with the squeezes the driver reports on /sculpt/squeezed.
       ros2 launch sculpt_sim franky_sim_cell.launch.xml   (installed by sculpt_sim)
       bringup, launch option franky_sim_cell (the venv; runs this file)
     The same nodes against a real robot: real_cell.launch.xml. -->
<launch>
  <arg name="config" default="$(env SCULPT_CONFIG_DIR $(find-pkg-share sculpt_bringup)/config)"
       description="the cell's config folder (node parameters, cell.yaml, goals/): $SCULPT_CONFIG_DIR, else the installed one"/>
  <arg name="slowdown" default="1.5"
       description="wall seconds per simulated second (>= 1): slack for the 1 kHz loop on shared cores"/>
  <!-- at shutdown each node gets SIGINT in the reverse of this file's order (bringup; ros2 launch
       signals them all at once), then SIGTERM after sigterm_timeout s, SIGKILL sigkill_timeout s
       later: the driver's safe abort (open, lift out) needs its seconds -->
  <arg name="sigterm_timeout" default="20" description="s a node has after SIGINT at shutdown before SIGTERM"/>
  <arg name="sigkill_timeout" default="5" description="s after SIGTERM before SIGKILL"/>
  <arg name="live_view" default="false"
       description="also serve the live web view (live_view, config/live_view.yaml: http://this-machine:8080)"/>
  <arg name="rviz" default="false"
       description="also start RViz2 with config/views/sculpt_cell.rviz (a full ROS install with rviz2)"/>
  <set_env name="SCULPT_CONFIG_DIR" value="$(var config)"/>
  <set_env name="FASTRTPS_DEFAULT_PROFILES_FILE" value="$(var config)/fastdds_large_data.xml"/>
  <set_env name="OMP_NUM_THREADS" value="1"/>
  <set_env name="OMP_WAIT_POLICY" value="PASSIVE"/>

  <!-- the simulated robot is the cell: its exit stops everything. The other nodes respawn: a
       dead one aborts the running episode and the next starts once it is back. -->
  <node pkg="sculpt_sim" exec="franky_sim" name="franky_sim" output="screen" on_exit="shutdown">
    <param from="$(var config)/franky_sim.yaml"/>
    <param name="hostname" value="127.0.0.1"/>
    <param name="slowdown" value="$(var slowdown)"/>
  </node>
  <node pkg="sculpt_sim" exec="fake_hardware" name="fake_hardware" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/fake_hardware.yaml"/>
    <param name="mode" value="follow"/>
  </node>
  <node pkg="sculpt_perception" exec="cell_frames" name="cell_frames" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/cell_frames.yaml"/>
    <param name="arm_id" value="fr3"/>
  </node>
  <node pkg="sculpt_robot" exec="gripper_driver" name="gripper_driver" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/gripper_driver.yaml"/>
    <param name="backend" value="franky"/>
    <param name="robot_ip" value="127.0.0.1"/>
    <!-- a simulated robot on a non-real-time kernel -->
    <param name="realtime_config" value="ignore"/>
    <!-- franky_sim starts alongside: keep trying to reach it for up to 2 min -->
    <param name="connect_timeout" value="120.0"/>
  </node>
  <node pkg="sculpt_perception" exec="cloud_fusion" name="cloud_fusion" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/cloud_fusion.yaml"/>
  </node>
  <node pkg="sculpt_policy" exec="policy_server" name="policy_server" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/policy_server.yaml"/>
  </node>
  <node pkg="sculpt_robot" exec="sculpt_loop" name="sculpt_loop" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/sculpt_loop.yaml"/>
  </node>
  <node pkg="sculpt_bringup" exec="live_view" name="live_view" output="screen"
        respawn="true" respawn_delay="1.0" if="$(var live_view)">
    <param from="$(var config)/live_view.yaml"/>
  </node>
  <!-- last in the file: stopped first -->
  <node pkg="rviz2" exec="rviz2" name="rviz2" output="screen" if="$(var rviz)"
        args="-d $(var config)/views/sculpt_cell.rviz"/>
</launch>
