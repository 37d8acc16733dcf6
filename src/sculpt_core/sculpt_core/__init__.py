"""The ROS-free core of the cell that the robot side and the simulator share."""
