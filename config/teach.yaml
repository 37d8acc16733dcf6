# ros2 run sculpt_robot teach --ros-args --params-file config/teach.yaml -p record_dir:=demos/x -p shape:=x
teach:
  ros__parameters:
    cell_config: cell.yaml
    backend: sim                 # sim (fake_hardware's HardwareCommand service) | franky (a Franka, hand-guided)
    hardware_service: /sim/hardware
    robot_ip: 172.16.0.2         # franky backend
    realtime_config: enforce     # franky backend: enforce (RT kernel) | ignore
    record_dir: ""               # required: one rosbag2 episode per demonstration here
    shape: demo                  # episode name prefix (x, line, cone); settable live
    goal: ""                     # "" = the demonstration's final state; else a goal name from goals_dir (settable live)
    poll_rate: 20.0              # Hz: hand pose and finger width samples
    close_threshold: 0.05        # m: fingers closing below this start a squeeze (wider ones: /sculpt/teach/mark)
    release_margin: 0.005        # m: opening this much past the tightest ends the squeeze
    clear_z: -1.0                # m: the cloud after waits until the hand is this high (< 0: the cell's safe height)
    capture_timeout: 10.0        # s for each /sculpt/capture
    connect_timeout: 30.0        # s, franky backend: keep trying this long to reach a robot that is not up yet
    command_timeout: 5.0         # s, sim backend: per state request
    diagnostics_period: 1.0
