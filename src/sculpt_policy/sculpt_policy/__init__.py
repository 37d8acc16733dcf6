"""SculptDiff policy: PointBERT encoder + conditional U-Net diffusion, baselines, training."""
