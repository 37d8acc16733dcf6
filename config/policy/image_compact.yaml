# The paper's image-based diffusion baseline, sized as compact.yaml: the same policy and
# training, but the encoder reads each cloud rendered to an image from one fixed camera
# (sculpt_policy/image_encoder.py: ResNet-18's layout at a quarter of its width, GroupNorm,
# sized for CPU training as compact's PointBERT is). Every point of the 2048-point cloud is
# rendered (the paper rendered its dense cloud).
policy:
  name: image_compact
  observation: image
  image: {size: 64, width: 16, latent_dim: 128, elevation_deg: 40.0, azimuth_deg: -90.0,
          extent: 1.0}
  num_points: 2048
  horizon: 4
  down_dims: [64, 128, 256]
  kernel_size: 5
  n_groups: 8
  step_embed_dim: 64
  train_steps: 100
  # DDPM-100, the paper's sampler (DDIM-10's chunks follow their initial noise more than the
  # goal: docs/eval/levers.md); ?sampler=ddim&steps=10 is the fast one.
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
  # The shipped models/image_compact (README, "Policies"); a step costs ~1.3x compact's.
  steps: 2500
  ema_power: 0.75
  val_every: 250
  save_every: 500
  bf16: false
  seed: 0
  final_state: true        # also learn to stop at a finished shape (training_samples.py)
  # as compact's: no rotation (the goals are fixed files, training_samples.py); any rotation
  # set here turns the cloud before it is rendered, as the paper made its image data
  rotation_deg: 0
  yaw_cut: widest_gap      # yaw's wrap where no demonstrated yaw lies (normalizer.py)
  # m: x, y, z ranges narrower than this widen to it (normalizer.py); 0: plain min-max.
  min_position_span: 0.0
  shapes: [x, line, cone]
