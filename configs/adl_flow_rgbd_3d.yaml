# ADL benchmark in 3D: RGB-D + the task's ordered per-part heatmaps as extra channels ->
# a 3D end-effector trajectory of 32 waypoints in metres (error reported in cm).
seed_everything: 0
model:
  class_path: affordflow.policies.Policy
  init_args:
    shapes: {image: [7, 96, 96]}
    action_dim: 3
    n_obs_steps: 1
    horizon: 32
    n_action_steps: 32
    obs_encoder: image
    obs_encoder_kwargs: {crop_shape: null, feature_dim: 64, num_keypoints: 32}
    network: unet1d
    network_kwargs: {down_dims: [64, 128, 256], kernel_size: 5, n_groups: 8}
    sampler: flow
    sampler_kwargs: {num_inference_steps: 16, solver: euler}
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
    modality: rgbd
    heatmaps: parts
    trajectory_space: 3d
    n_waypoints: 32
trainer:
  max_epochs: 20
  check_val_every_n_epoch: 5
  gradient_clip_val: 1.0
  log_every_n_steps: 10
  callbacks:
    - class_path: affordflow.callbacks.trajectory.TrajectoryEvalCallback
      init_args: {n_images: 8}
