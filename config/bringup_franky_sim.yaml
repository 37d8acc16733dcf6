# Rehearsal of the real cell without an arm: `bringup --config bringup_franky_sim.yaml`.
# The real driver code path (gripper_driver's franky backend) drives a simulated Franka
# (franky_sim: franky-sim's MuJoCo FR3 behind the libfranka protocol, on 127.0.0.1), while
# fake_hardware in follow mode keeps the simulated clay and cameras in step with the squeezes
# the driver reports on /sculpt/squeezed. Pointing it at a real robot: bringup_real.yaml.
environment:
  FASTRTPS_DEFAULT_PROFILES_FILE: fastdds_large_data.xml
  OMP_NUM_THREADS: "1"
  OMP_WAIT_POLICY: PASSIVE
nodes:
  - {name: franky_sim, package: sculpt_sim, executable: franky_sim,
     args: ["-p", "hostname:=127.0.0.1", "-p", "slowdown:=1.5"]}
  - {name: fake_hardware, package: sculpt_sim, executable: fake_hardware, params: fake_hardware.yaml,
     args: ["-p", "mode:=follow"]}
  - {name: cloud_fusion, package: sculpt_perception, executable: cloud_fusion, params: cloud_fusion.yaml}
  - {name: policy_server, package: sculpt_policy, executable: policy_server, params: policy_server.yaml}
  - {name: gripper_driver, package: sculpt_robot, executable: gripper_driver, params: gripper_driver.yaml,
     args: ["-p", "backend:=franky", "-p", "robot_ip:=127.0.0.1", "-p", "realtime_config:=ignore",
            "-p", "connect_timeout:=120.0"]}
  - {name: sculpt_loop, package: sculpt_robot, executable: sculpt_loop, params: sculpt_loop.yaml}
