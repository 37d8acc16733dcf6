# ros2 run sculpt_perception cell_frames --ros-args --params-file config/cell_frames.yaml
cell_frames:
  ros__parameters:
    cell_config: cell.yaml          # cameras, their frames and the calibrated extrinsics (config/ relative)
    extrinsics_file: ""             # refined extrinsics from sculpt-calibrate, watched for changes ('' = the cell's)
    arm_id: ""                      # franka_description's arm_id (fr3, fp3, panda): base -> <arm_id>_link0 when not the base ('' = none)
    watch_period: 1.0               # s, how often the extrinsics file is checked for a new version
