# Calibration target for `sculpt-calibrate target`: a stepped block of three boxes, each resting
# wholly on the one listed before it, offsets and yaws chosen so that no rotation or mirror maps
# it onto itself (registration has one answer from every camera). REP 103: metres, radians.
# How to build and place it: docs/calibration.md.
name: stepped_block_v1

# Target frame: origin at the centre of the first box's bottom face, z up, x along its first
# size. pose = base <- target, where the lab puts it: here centred on the stage top, the first
# box's edges parallel to the stage's (z is the stage top of config/cell.yaml).
pose:
  position: [0.60, 0.0, 0.10]
  yaw: 0.0

boxes:                      # size [x, y, z]; bottom_centre in the target frame; yaw about z
  - {size: [0.090, 0.070, 0.030], bottom_centre: [0.0, 0.0, 0.0], yaw: 0.0}
  - {size: [0.050, 0.035, 0.025], bottom_centre: [0.012, -0.008, 0.030], yaw: 0.35}
  - {size: [0.022, 0.022, 0.020], bottom_centre: [0.016, -0.006, 0.055], yaw: -0.30}

colour: [200, 200, 200]     # simulator only; build it matte, not clay-coloured

registration:               # defaults in sculpt_perception/calibration_target.py
  search_margin: 0.10       # crop radius beyond the target: a guess up to ~3 cm / 5 deg off
  voxel: 0.004              # global registration (RANSAC on FPFH) resolution
  min_fitness: 0.8          # a camera whose fit is worse is refused (nothing written)
  max_rmse: 0.0015
