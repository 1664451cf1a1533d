# The main job: a flow-matching policy on the ADL benchmark. Observation = RGB image with
# the task's ground-truth affordance heatmap as a 4th channel; output = a 2D trajectory of
# 32 waypoints (pixels), predicted open loop (To = 1, Tp = Ta = 32). ResNet-18 (GroupNorm,
# spatial softmax) + ConditionalUnet1D. With data_dir: null a small dataset (200 scenes x
# 10 tasks) is generated once into the cache, so this runs on a fresh machine. CPU-sized:
# 96x96 images; use image_size: 224 and more scenes/epochs on a GPU. The ADL baselines are
# deltas over this file (configs/adl/*.yaml):
#   python -m affordflow.fit --config configs/adl_flow.yaml
# Observation shapes, action size and the window (To = 1, Tp = Ta = n_waypoints) come from
# the datamodule (fit.py links them).
seed_everything: 0
model:
  class_path: affordflow.policies.Policy
  init_args:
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
    # warns when the observation encoder's features collapse (docs/pipeline.md)
    - class_path: affordflow.callbacks.observation_use.ObservationUseMonitor
      init_args: {every_n_steps: 100}
