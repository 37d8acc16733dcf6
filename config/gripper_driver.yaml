# ros2 run sculpt_robot gripper_driver --ros-args --params-file config/gripper_driver.yaml
gripper_driver:
  ros__parameters:
    cell_config: cell.yaml       # workspace limits, speeds, hold time, force, observation pose
    backend: sim                 # sim (fake_hardware) | franky (a Franka via franky-control)
    hardware_service: /sim/hardware
    robot_ip: 172.16.0.2         # franky backend: the robot's address (FCI)
    realtime_config: enforce     # enforce (a real-time kernel) | ignore (simulated robots, non-RT kernels)
    home_gripper: true           # home the gripper at start-up (false when clay may be between the fingers)
    collision_torque_thresholds: [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0]   # Nm per joint
    collision_force_thresholds: [20.0, 20.0, 20.0, 25.0, 25.0, 25.0]          # N, N, N, Nm, Nm, Nm
    descent_contact_force: 10.0  # N along z: contact on a descent aborts it (below the thresholds)
    max_joint_dynamics_factor: 0.2   # cap on velocity/acceleration/jerk factors of every motion
    connect_timeout: 30.0        # s to keep trying to reach a robot that is not up yet
    squeeze_topic: /sculpt/squeezed  # each squeeze (measured pose + width), for follow-mode simulators
    command_timeout: 60.0        # s per hardware command
    estop_release: true          # after an e-stop: open the fingers and lift straight up off the clay
    diagnostics_period: 1.0      # s between /diagnostics messages (backend, e-stop, gripper)
    tf_period: 0.2               # s, between state reads for the fingertip frame on /tf (and /joint_states on franky)
    arm_id: fr3                  # franka_description arm_id: /joint_states names <arm_id>_joint1..7, <arm_id>_finger_joint1/2
    shutdown_wait: 30.0          # s: at SIGINT/SIGTERM mid-grasp, the longest wait for its safe abort (open, retreat)
