# SculptDiff as in the paper: PointBERT (G=64, K=32, 12 layers, width 384, 6 heads) with a
# 768 -> 1024 -> 512 -> 512 projection head, U-Net 256/512/1024, kernel 5, 8 groups, step
# embedding 256. A CPU training step takes seconds here: train it on a GPU.
policy:
  name: paper
  num_points: 2048
  horizon: 4
  encoder: {num_group: 64, group_size: 32, encoder_dims: 256, pointnet_dims: [128, 256, 512],
            trans_dim: 384, depth: 12, num_heads: 6, head_dims: [1024, 512, 512], drop_path: 0.1}
  down_dims: [256, 512, 1024]
  kernel_size: 5
  n_groups: 8
  step_embed_dim: 256
  train_steps: 100
  sampler: ddim
  inference_steps: 8
  cloud_scale: 0.1
train:
  batch_size: 64
  lr: 1.0e-4
  weight_decay: 1.0e-6
  warmup_steps: 500
  steps: 30000
  ema_power: 0.75
  val_every: 1000
  save_every: 2000
  bf16: true
  seed: 0
  final_state: true        # also learn to stop at a finished shape (training_samples.py)
  rotation_deg: 180        # the paper's: any whole degree, state and goal together
  yaw_cut: widest_gap      # yaw's wrap where no demonstrated yaw lies (normalizer.py)
  shapes: [x, line, cone]
