<!-- The simulated cell: fake_hardware (simulated clay, arm and four virtual D415s), fusion,
     policy, driver and loop, each its own process with its parameters file.
       ros2 launch sculpt_sim sim_cell.launch.xml          (a ROS install; installed by sculpt_sim)
       bringup                                             (the venv; runs this file) -->
<launch>
  <arg name="config" default="$(env SCULPT_CONFIG_DIR $(find-pkg-share sculpt_bringup)/config)"
       description="the cell's config folder (node parameters, cell.yaml, goals/): $SCULPT_CONFIG_DIR, else the installed one"/>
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
  <!-- 5 MB clouds over shared memory (over UDP about half of them were lost at 10 Hz) -->
  <set_env name="FASTRTPS_DEFAULT_PROFILES_FILE" value="$(var config)/fastdds_large_data.xml"/>
  <!-- the nodes share the CPU: one OpenMP thread each, none busy-waiting -->
  <set_env name="OMP_NUM_THREADS" value="1"/>
  <set_env name="OMP_WAIT_POLICY" value="PASSIVE"/>

  <!-- every node respawns: a dead one aborts the running episode (the loop names it) and the
       next episode starts once it is back. The hardware first, the driver right after it
       (stopped last but the hardware), the loop last (stopped first). -->
  <node pkg="sculpt_sim" exec="fake_hardware" name="fake_hardware" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/fake_hardware.yaml"/>
  </node>
  <node pkg="sculpt_perception" exec="cell_frames" name="cell_frames" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/cell_frames.yaml"/>
  </node>
  <node pkg="sculpt_robot" exec="gripper_driver" name="gripper_driver" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/gripper_driver.yaml"/>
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
