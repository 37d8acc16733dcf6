# ros2 run sculpt_policy policy_server --ros-args --params-file config/policy_server.yaml
policy_server:
  ros__parameters:
    policies: ["compact=models/compact", "heuristic=heuristic:radial", "heuristic_linear=heuristic:linear"]
    default_policy: compact
    min_points: 64
    max_points: 200000
    base_frame: panda_link0      # "" accepts any frame (state and goal must still agree)
    device: cpu                  # cpu | cuda
    torch_threads: 1             # share the CPU with the other nodes
    warmup: true
