# ros2 run sculpt_robot gripper_driver --ros-args --params-file config/gripper_driver.yaml
gripper_driver:
  ros__parameters:
    cell_config: cell.yaml       # workspace limits, speeds, hold time, force, observation pose
    backend: sim                 # sim (fake_hardware) | franky (a Franka via franky-control)
    hardware_service: /sim/hardware
    robot_ip: 172.16.0.2         # franky backend
    command_timeout: 60.0        # s per hardware command
    estop_release: true          # after an e-stop: open the fingers and lift straight up off the clay
