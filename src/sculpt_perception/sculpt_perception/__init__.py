"""Perception for the SculptDiff cell: fuse four D415 clouds into the 2048-point clay cloud."""
