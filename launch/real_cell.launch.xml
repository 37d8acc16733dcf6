<!-- The real cell: four RealSense D415s through realsense-ros 4.x and a Franka through franky
     (installed by sculpt_bringup, which pulls in no simulator).
       ros2 launch sculpt_bringup real_cell.launch.xml cam1_serial:=... cam2_serial:=... \
           cam3_serial:=... cam4_serial:=... [robot_ip:=172.16.0.2] [policy_server:=false]
     Each camera is realsense-ros' rs_launch.py with camera_namespace:=camN camera_name:=camN:
     clouds on /camN/camN/depth/color/points in camN_depth_optical_frame (align_depth off:
     with it on they would come in camN_color_optical_frame), as config/cell.yaml expects.
     bringup (launch option real_cell) runs the nodes of this file and prints the camera
     commands: it runs launch XML only. cameras:=false when the cameras are started elsewhere. -->
<launch>
  <arg name="config" default="$(env SCULPT_CONFIG_DIR $(find-pkg-share sculpt_bringup)/config)"
       description="the cell's config folder (node parameters, cell.yaml, goals/): $SCULPT_CONFIG_DIR, else the installed one"/>
  <!-- at shutdown each node gets SIGINT in the reverse of this file's order (bringup; ros2 launch
       signals them all at once), then SIGTERM after sigterm_timeout s, SIGKILL sigkill_timeout s
       later: the driver's safe abort (open, lift out) needs its seconds -->
  <arg name="sigterm_timeout" default="20" description="s a node has after SIGINT at shutdown before SIGTERM"/>
  <arg name="sigkill_timeout" default="5" description="s after SIGTERM before SIGKILL"/>
  <arg name="robot_ip" default="172.16.0.2" description="the Franka's FCI address"/>
  <arg name="cameras" default="true" description="start the four realsense-ros cameras"/>
  <arg name="policy_server" default="true"
       description="start policy_server here (false: it runs on another machine of the ROS graph)"/>
  <arg name="depth_profile" default="640x480x30"
       description="D415 depth mode WIDTHxHEIGHTxFPS (config/cell.yaml camera_model must match)"/>
  <arg name="rate_warn_hz" default="20.0"
       description="/diagnostics WARN when a camera's cloud rate drops below this (2/3 of its fps)"/>
  <arg name="rate_error_hz" default="5.0" description="... and ERROR below this"/>
  <arg name="live_view" default="false"
       description="also serve the live web view (live_view, config/live_view.yaml: http://this-machine:8080)"/>
  <arg name="rviz" default="false"
       description="also start RViz2 with config/views/sculpt_cell.rviz (a full ROS install with rviz2)"/>
  <set_env name="SCULPT_CONFIG_DIR" value="$(var config)"/>
  <!-- 5 MB clouds over shared memory; realsense-ros publishes through the same profile -->
  <set_env name="FASTRTPS_DEFAULT_PROFILES_FILE" value="$(var config)/fastdds_large_data.xml"/>
  <set_env name="OMP_NUM_THREADS" value="1"/>
  <set_env name="OMP_WAIT_POLICY" value="PASSIVE"/>

  <group if="$(var cameras)">
    <group>   <!-- scoped: rs_launch.py's arguments stay with this camera -->
      <arg name="cam1_serial" description="serial number of cam1's D415 (digits, as rs-enumerate-devices prints it)"/>
      <include file="$(find-pkg-share realsense2_camera)/launch/rs_launch.py">
        <arg name="camera_namespace" value="cam1"/>
        <arg name="camera_name" value="cam1"/>
        <arg name="serial_no" value="_$(var cam1_serial)"/>
        <arg name="pointcloud.enable" value="true"/>
        <arg name="pointcloud.ordered_pc" value="true"/>   <!-- per-pixel averages in calibration -->
        <arg name="depth_module.depth_profile" value="$(var depth_profile)"/>
        <arg name="align_depth.enable" value="false"/>
      </include>
    </group>
    <group>   <!-- scoped: rs_launch.py's arguments stay with this camera -->
      <arg name="cam2_serial" description="serial number of cam2's D415 (digits, as rs-enumerate-devices prints it)"/>
      <include file="$(find-pkg-share realsense2_camera)/launch/rs_launch.py">
        <arg name="camera_namespace" value="cam2"/>
        <arg name="camera_name" value="cam2"/>
        <arg name="serial_no" value="_$(var cam2_serial)"/>
        <arg name="pointcloud.enable" value="true"/>
        <arg name="pointcloud.ordered_pc" value="true"/>   <!-- per-pixel averages in calibration -->
        <arg name="depth_module.depth_profile" value="$(var depth_profile)"/>
        <arg name="align_depth.enable" value="false"/>
      </include>
    </group>
    <group>   <!-- scoped: rs_launch.py's arguments stay with this camera -->
      <arg name="cam3_serial" description="serial number of cam3's D415 (digits, as rs-enumerate-devices prints it)"/>
      <include file="$(find-pkg-share realsense2_camera)/launch/rs_launch.py">
        <arg name="camera_namespace" value="cam3"/>
        <arg name="camera_name" value="cam3"/>
        <arg name="serial_no" value="_$(var cam3_serial)"/>
        <arg name="pointcloud.enable" value="true"/>
        <arg name="pointcloud.ordered_pc" value="true"/>   <!-- per-pixel averages in calibration -->
        <arg name="depth_module.depth_profile" value="$(var depth_profile)"/>
        <arg name="align_depth.enable" value="false"/>
      </include>
    </group>
    <group>   <!-- scoped: rs_launch.py's arguments stay with this camera -->
      <arg name="cam4_serial" description="serial number of cam4's D415 (digits, as rs-enumerate-devices prints it)"/>
      <include file="$(find-pkg-share realsense2_camera)/launch/rs_launch.py">
        <arg name="camera_namespace" value="cam4"/>
        <arg name="camera_name" value="cam4"/>
        <arg name="serial_no" value="_$(var cam4_serial)"/>
        <arg name="pointcloud.enable" value="true"/>
        <arg name="pointcloud.ordered_pc" value="true"/>   <!-- per-pixel averages in calibration -->
        <arg name="depth_module.depth_profile" value="$(var depth_profile)"/>
        <arg name="align_depth.enable" value="false"/>
      </include>
    </group>
  </group>

  <!-- the driver does not respawn on the robot: a new one homes the gripper, maybe on clay,
       and an arm whose driver died wants a person's look: its exit stops the cell. Fusion,
       the policy and the loop respawn (a dead one aborts the episode; the next starts once it
       is back). The driver first (stopped last), the loop last (stopped first). -->
  <node pkg="sculpt_robot" exec="gripper_driver" name="gripper_driver" output="screen"
        on_exit="shutdown">
    <param from="$(var config)/gripper_driver.yaml"/>
    <param name="backend" value="franky"/>
    <param name="robot_ip" value="$(var robot_ip)"/>
    <!-- libfranka's default: a real-time kernel -->
    <param name="realtime_config" value="enforce"/>
  </node>
  <!-- base -> camN_link for realsense-ros' trees (and base -> fr3_link0 for the arm's
       description); it follows a rewritten extrinsics file without a restart -->
  <node pkg="sculpt_perception" exec="cell_frames" name="cell_frames" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/cell_frames.yaml"/>
    <param name="arm_id" value="fr3"/>
  </node>
  <node pkg="sculpt_perception" exec="cloud_fusion" name="cloud_fusion" output="screen"
        respawn="true" respawn_delay="1.0">
    <param from="$(var config)/cloud_fusion.yaml"/>
    <!-- every capture from all four cameras -->
    <param name="min_cameras" value="4"/>
    <param name="diagnostics.rate_warn_hz" value="$(var rate_warn_hz)"/>
    <param name="diagnostics.rate_error_hz" value="$(var rate_error_hz)"/>
  </node>
  <node pkg="sculpt_policy" exec="policy_server" name="policy_server" output="screen"
        if="$(var policy_server)" respawn="true" respawn_delay="1.0">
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
