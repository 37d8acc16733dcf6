# The paper's image-based ACT baseline: act_compact.yaml with image_compact.yaml's image encoder.
# Its transformer's keys: sculpt_policy/policies/act/configuration.py.
policy:
  name: act_image_compact
  kind: act
  observation: image      # the image baseline: see image_compact.yaml
  image: {size: 64, width: 16, latent_dim: 128, elevation_deg: 40.0, azimuth_deg: -90.0,
          extent: 1.0}
  num_points: 2048
  horizon: 4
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
  steps: 2500
  ema_power: 0.75
  val_every: 250
  save_every: 500
  bf16: false
  seed: 0
  final_state: true        # also learn to stop at a finished shape (training_samples.py)
  rotation_deg: 0          # no rotation: the goals are fixed files (training_samples.py)
  yaw_cut: widest_gap      # yaw's wrap where no demonstrated yaw lies (normalizer.py)
  shapes: [x, line, cone]
