# The real cell: four realsense-ros D415s (started by their own launch files, publishing
# /camN/camera/depth/color/points) and a Franka through franky. `bringup --config bringup_real.yaml`
environment:
  FASTRTPS_DEFAULT_PROFILES_FILE: fastdds_large_data.xml
  OMP_NUM_THREADS: "1"
  OMP_WAIT_POLICY: PASSIVE
nodes:
  - {name: cloud_fusion, package: sculpt_perception, executable: cloud_fusion, params: cloud_fusion.yaml}
  - {name: policy_server, package: sculpt_policy, executable: policy_server, params: policy_server.yaml}
  - {name: gripper_driver, package: sculpt_robot, executable: gripper_driver, params: gripper_driver.yaml,
     args: ["-p", "backend:=franky", "-p", "robot_ip:=172.16.0.2", "-p", "realtime_config:=enforce"]}
  - {name: sculpt_loop, package: sculpt_robot, executable: sculpt_loop, params: sculpt_loop.yaml}
