# The SculptDiff cell: geometry, calibration and perception settings, in the robot base frame
# (REP 103: metres, radians). Used by perception, the simulator, the driver and the loop.
base_frame: panda_link0

stage:                        # the elevated stage the clay is fixed to
  centre: [0.60, 0.0]         # xy of the stage centre
  top_z: 0.10                 # height of the stage top
  half_size: [0.06, 0.06]     # the stage top is 12 x 12 cm
  colour: [150, 150, 155]     # grey (rgb, simulator only)

clay:                         # the default block (simulator) and its colour
  size: [0.08, 0.08, 0.05]
  colour: [55, 150, 70]       # green clay

gripper:                      # Franka Panda hand with 3D-printed flat fingertips
  max_opening: 0.08           # fingertip distance when fully open
  pad_width: 0.04             # fingertip extent along the finger plane (perpendicular to closing)
  pad_height: 0.03            # fingertip height, centred on the fingertip midpoint
  finger_thickness: 0.01      # fingertip extent along the closing axis
  colour: [40, 40, 40]

workspace:                    # the driver rejects (never clamps) grasps outside these
  x: [0.52, 0.68]
  y: [-0.08, 0.08]
  z: [0.116, 0.20]             # fingertip midpoint; the pad bottom (z - pad_height/2) stays floor_margin above the stage top
  width: [0.004, 0.08]
  yaw: [-1.5707963267948966, 1.5707963267948966]
  clearance: 0.08             # approach height above the grasp z
  max_speed: 0.10             # m/s, Cartesian
  max_gripper_speed: 0.05     # m/s, fingers
  hold_time: 1.0              # s, squeeze hold (the reference code sleeps 3 s)
  floor_margin: 0.001         # m, the pad bottom never closer to the stage top than this
observation_pose: [0.60, 0.0, 0.425]   # xyz of the fingertip midpoint while the cameras look

camera_model:                 # Intel RealSense D415 depth at 640x480
  width: 640
  height: 480
  fx: 615.0
  fy: 615.0
  cx: 320.0
  cy: 240.0
  min_range: 0.16
  max_range: 3.0
  noise_at_1m: 0.002          # depth noise std (m) at 1 m, growing with range squared
  grazing_dropout_deg: 75.0   # surfaces seen more obliquely than this give no depth

# Four D415s as realsense-ros 4.x publishes them when started with camera_namespace:=camN
# camera_name:=camN pointcloud.enable:=true align_depth.enable:=false (README, "Real cameras"):
# topic /camN/camN/depth/color/points in camN_depth_optical_frame. With align_depth.enable:=true
# the clouds come in camN_color_optical_frame: set frame_id so, and calibrate that frame.
cameras:
  - name: cam1
    topic: /cam1/cam1/depth/color/points
    frame_id: cam1_depth_optical_frame
    extrinsics:   # base <- optical frame (z forward, x right, y down)
      position: [0.8970, 0.2970, 0.4800]
      orientation: [-0.347673, -0.839356, 0.386049, 0.159907]   # x, y, z, w
  - name: cam2
    topic: /cam2/cam2/depth/color/points
    frame_id: cam2_depth_optical_frame
    extrinsics:   # base <- optical frame (z forward, x right, y down)
      position: [0.3030, 0.2970, 0.4800]
      orientation: [-0.347673, 0.839356, -0.386049, 0.159907]   # x, y, z, w
  - name: cam3
    topic: /cam3/cam3/depth/color/points
    frame_id: cam3_depth_optical_frame
    extrinsics:   # base <- optical frame (z forward, x right, y down)
      position: [0.3030, -0.2970, 0.4800]
      orientation: [-0.839356, 0.347673, -0.159907, 0.386049]   # x, y, z, w
  - name: cam4
    topic: /cam4/cam4/depth/color/points
    frame_id: cam4_depth_optical_frame
    extrinsics:   # base <- optical frame (z forward, x right, y down)
      position: [0.8970, -0.2970, 0.4800]
      orientation: [-0.839356, -0.347673, 0.159907, 0.386049]   # x, y, z, w

fusion:
  crop:
    box_min: [0.50, -0.10, 0.09]
    box_max: [0.70, 0.10, 0.26]
    sphere_centre: [0.60, 0.0, 0.12]
    sphere_radius: 0.13
    z_above: 0.10             # the stage top; points must be above it
    z_margin: 0.002
  colour:                     # green clay; HSV alternative: {space: hsv, ranges: {h: [80, 160], s: [0.25, 1.0]}}
    space: lab
    ranges: {L: [25.0, null], a: [null, -5.0], b: [-5.0, null]}   # L > 25 rejects dark noisy pixels (fingers, shadows)
  outliers: {before_colour: false, after_colour: true, method: grid, cell: 0.004, min_density: 8, relative_density: 0.1, std_ratio: 2.0, neighbours: 20}
  base_plane: {enabled: true, spacing: 0.003, footprint_cell: 0.004, closing_cells: 1}
  downsample: {points: 2048, method: fps, seed: 0, when_too_few: upsample, fps_candidates: 8192}
  min_clay_points: 64
