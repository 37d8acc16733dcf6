# The simulated cell: `bringup` (or `bringup --config bringup_sim.yaml`). Each node runs in
# its own process with the parameters file named here (config/ relative).
environment:
  FASTRTPS_DEFAULT_PROFILES_FILE: fastdds_large_data.xml   # 5 MB clouds over shared memory
  OMP_NUM_THREADS: "1"              # nodes share the CPU: one OpenMP thread each
  OMP_WAIT_POLICY: PASSIVE
nodes:
  - {name: fake_hardware, package: sculpt_sim, executable: fake_hardware, params: fake_hardware.yaml}
  - {name: cloud_fusion, package: sculpt_perception, executable: cloud_fusion, params: cloud_fusion.yaml}
  - {name: policy_server, package: sculpt_policy, executable: policy_server, params: policy_server.yaml}
  - {name: gripper_driver, package: sculpt_robot, executable: gripper_driver, params: gripper_driver.yaml}
  - {name: sculpt_loop, package: sculpt_robot, executable: sculpt_loop, params: sculpt_loop.yaml}
