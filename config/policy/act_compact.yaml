# The ACT baseline on the compact point-cloud encoder (no temporal aggregation, as the paper).
# Its transformer's keys: sculpt_policy/policies/act/configuration.py.
policy:
  name: act_compact
  kind: act
  num_points: 512
  horizon: 4
  encoder: {num_group: 32, group_size: 16, encoder_dims: 64, pointnet_dims: [32, 64, 64],
            trans_dim: 128, depth: 4, num_heads: 4, head_dims: [256, 128], drop_path: 0.0}
  dim_model: 128
  layers: 2
  heads: 4
  latent_dim: 32
  kl_weight: 10.0
  # actions, the original ACT's: the CVAE reads the demonstrated chunk and the previous
  # action, not the clouds (observation: also the cloud latents; docs/eval/levers.md).
  cvae_input: actions
  cloud_scale: 0.1
train:
  batch_size: 64
  lr: 1.0e-4
  weight_decay: 1.0e-6
  warmup_steps: 100
  # Fewer steps give every goal the same final shape (docs/eval/levers.md).
  steps: 4500
  ema_power: 0.75
  val_every: 250
  save_every: 500
  bf16: false
  seed: 0
  final_state: true        # also learn to stop at a finished shape (training_samples.py)
  rotation_deg: 0          # no rotation: the goals are fixed files (training_samples.py)
  yaw_cut: widest_gap      # yaw's wrap where no demonstrated yaw lies (normalizer.py)
  shapes: [x, line, cone]
