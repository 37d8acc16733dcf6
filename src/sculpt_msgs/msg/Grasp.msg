# One parallel-gripper squeeze, the 5-DoF action of SculptDiff.
# All values in the robot base frame, REP 103 units (metres, radians).

# Fingertip midpoint at the end of the squeeze (m).
float64 x
float64 y
float64 z
# Rotation of the fingers' closing axis about +z (rad), wrapped to [-pi/2, pi/2):
# a parallel gripper is symmetric under a 180 degree turn, so yaw and yaw+pi are the same grasp.
float64 yaw
# Final distance between the fingertips at the end of the squeeze (m).
float64 width
