# ADL benchmark, transformer behaviour-cloning baseline: one deterministic trajectory per
# observation (MSE), the same observation and data as adl_flow.yaml.
seed_everything: 0
model:
  class_path: affordflow.policies.Policy
  init_args:
    shapes: {image: [4, 96, 96]}
    action_dim: 2
    n_obs_steps: 1
    horizon: 32
    n_action_steps: 32
    obs_encoder: image
    obs_encoder_kwargs: {crop_shape: null, feature_dim: 64, num_keypoints: 32}
    network: transformer
    network_kwargs: {n_layer: 4, n_head: 4, n_emb: 128, p_drop: 0.1}
    sampler: regression
    lr: 3.0e-4
    weight_decay: 1.0e-6
    warmup_steps: 100
    ema_max_decay: 0.999
data:
  class_path: affordflow.datamodules.adl.ADLPolicyDataModule
  init_args:
    data_dir: null
    image_size: 96
    batch_size: 32
    modality: rgb
    heatmaps: sum
    trajectory_space: 2d
    n_waypoints: 32
trainer:
  max_epochs: 20
  check_val_every_n_epoch: 5
  gradient_clip_val: 1.0
  log_every_n_steps: 10
  callbacks:
    - class_path: affordflow.callbacks.trajectory.TrajectoryEvalCallback
      init_args: {n_images: 8}
