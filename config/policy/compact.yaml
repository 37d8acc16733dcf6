# Compact SculptDiff for CPU training and fast inference: the same architecture, smaller.
policy:
  name: compact
  num_points: 512
  horizon: 4
  encoder: {num_group: 32, group_size: 16, encoder_dims: 64, pointnet_dims: [32, 64, 64],
            trans_dim: 128, depth: 4, num_heads: 4, head_dims: [256, 128], drop_path: 0.0}
  down_dims: [64, 128, 256]
  kernel_size: 5
  n_groups: 8
  step_embed_dim: 64
  train_steps: 100
  # DDPM-100, the paper's sampler (DDIM-10's chunks follow their initial noise more than the
  # goal: docs/eval/levers.md): what the teacher samples with. The shipped models/compact
  # answers by the consistency net sculpt-distill adds, refined and its stops checked by this
  # net (README, "compact's default"); this sampler stays a spec away:
  # models/compact?sampler=ddpm&consensus=8&resample=each.
  sampler: ddpm
  inference_steps: 10     # for sampler ddim only
  # 8 chunks sampled in one batch, the one in the densest mode executed: X's demonstrations
  # start at +45 or -45 deg and one sample may pick a yaw between them (docs/eval/levers.md);
  # about twice the inference time of ?consensus=1 (one sample).
  consensus: 8
  cloud_scale: 0.1
train:
  batch_size: 64
  lr: 1.0e-4
  weight_decay: 1.0e-6
  warmup_steps: 100
  # The shipped models/compact: the validation loss and the closed loop stop improving at
  # ~6000 (docs/eval/levers.md). ~90 min on one core.
  steps: 7500
  ema_power: 0.75
  val_every: 250
  save_every: 500
  bf16: false
  seed: 0
  final_state: true        # also learn to stop at a finished shape (training_samples.py)
  rotation_deg: 0          # no rotation: the goals are fixed files (training_samples.py)
  yaw_cut: widest_gap      # yaw's wrap where no demonstrated yaw lies (normalizer.py)
  # m: x, y, z ranges narrower than this widen to it (normalizer.py); 0: plain min-max.
  min_position_span: 0.0
  shapes: [x, line, cone]
