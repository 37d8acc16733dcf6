# ros2 run sculpt_perception cloud_fusion --ros-args --params-file config/cloud_fusion.yaml
cloud_fusion:
  ros__parameters:
    cell_config: cell.yaml          # cameras, extrinsics and fusion settings (config/ relative)
    extrinsics_file: ""             # optional: refined extrinsics from sculpt-calibrate
    # camera_topics: [...]          # default: the topics in cell.yaml (realsense-ros naming)
    sync_slop: 0.05                 # s: camera stamps within this of the newest make a group
    camera_timeout: 1.0             # s: a camera silent this long counts as dead
    missing_camera: fuse_others     # fuse_others (and warn) | refuse
    min_cameras: 4                  # a capture or published cloud from fewer cameras fails with the reason
    publish_rate: 10.0              # Hz, at most, on output_topic (fused only when a camera has a new frame)
    capture_timeout: 5.0            # s, when a CaptureCloud request gives timeout <= 0
    max_capture_timeout: 30.0       # s: longer request timeouts are cut to this
    max_input_points: 2000000       # larger declared clouds are dropped with a warning
    check_frames: true              # drop clouds whose frame_id is not the calibrated one
    diagnostics_period: 1.0         # s, /diagnostics: per camera rate, age, dropped/malformed, points after crop
    diagnostics:
      rate_warn_hz: 1.0             # camera arrival rate below this: WARN (the real cell: ~2/3 of the camera fps)
      rate_error_hz: 0.2            # below this: ERROR
      age_warn_s: 1.0               # last cloud older than this: WARN
      age_error_s: 5.0              # older: ERROR
      min_points_warn: 500          # fewer points left after the crop: WARN (camera moved, or clay gone)
      failure_window_s: 60.0        # the fusion status is WARN this long after a failed capture
    output_topic: /sculpt/clay_cloud
    capture_service: /sculpt/capture
