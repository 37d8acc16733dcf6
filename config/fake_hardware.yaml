# ros2 run sculpt_sim fake_hardware --ros-args --params-file config/fake_hardware.yaml
fake_hardware:
  ros__parameters:
    mode: sim                   # sim (simulated clay and arm) | follow (clay only, squeezes from squeeze_topic) | replay (a rosbag2 episode)
    squeeze_topic: /sculpt/squeezed   # follow mode: squeezes another driver executed
    cell_config: cell.yaml
    backend: mpm                # clay simulator: mpm (faithful) | voxel (smoke tests only)
    seed: 0                     # block variation; set live, the next /sim/reset uses exactly it
    reset_jitter: 0.0           # m: random variation of the block size on /sim/reset
    camera_rate: 2.0            # Hz per camera
    time_scale: 0.0             # motion time = distance / speed x this (1.0 = real speed)
    render_fingers: false       # re-render with the fingers in view after each move
    bag: ""                     # replay mode: a rosbag2 directory
    camera_resolution: ""       # "" = cell.yaml's camera_model; or a D415 depth mode: 640x480 | 848x480 | 424x240
    camera_max_range: 0.0       # m, like realsense-ros threshold_filter.max_distance (<= 0: cell.yaml's)
    organized: true             # true: H x W (realsense-ros pointcloud.ordered_pc); false: valid points only (realsense-ros default)
    invalid_depth: zero         # organised clouds: a pixel without depth is (0,0,0) as realsense-ros writes it | nan
    align_depth: false          # true: clouds in camN_color_optical_frame, as with realsense-ros align_depth.enable
    hardware_service: /sim/hardware
    muted_cameras: ""           # fault drills: e.g. "cam2,cam3" stop publishing (settable live)
