# ros2 run sculpt_robot sculpt_loop --ros-args --params-file config/sculpt_loop.yaml
sculpt_loop:
  ros__parameters:
    cell_config: cell.yaml
    max_grasps: 15               # default when the goal's max_grasps is 0
    replan_each_grasp: false     # false: execute the whole predicted chunk (as the reference)
    seed: 0                      # 0: random sampling; N: prediction k of an episode uses seed N*1000+k
    cd_threshold: 0.0            # m: stop when the Chamfer distance is below (0 = off)
    min_grasps: 0                # a stop token before this many grasps is ignored, the policy asked again
    capture_timeout: 10.0
    predict_timeout: 60.0
    execute_timeout: 120.0
    server_wait: 30.0            # s to wait for capture / policy / driver to appear
    execute_stall_timeout: 30.0  # s without driver feedback mid-grasp = driver down: abort
    policy_ping_timeout: 5.0     # s: the policy must answer before each queued chunk grasp
    record_dir: ""               # record each episode as a rosbag2 directory here
    compute_emd: true
    min_goal_points: 64          # a goal cloud in the request must have this many finite points
    max_goal_points: 200000      # and declare at most this many
    goals_dir: ""                # goal clouds by name ("" = config/goals)
    diagnostics_period: 1.0      # s between /diagnostics messages (episode state, servers reachable)
