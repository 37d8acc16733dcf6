# ros2 run sculpt_sim franky_sim --ros-args --params-file config/franky_sim.yaml
franky_sim:
  ros__parameters:
    hostname: 127.0.0.1             # the address the simulated robot and gripper servers bind (ports 1337, 1338)
    slowdown: 1.5                   # wall seconds per simulated second (>= 1): slack for the 1 kHz loop on shared cores
