# Push-T on images (96x96 RGB + agent position), the base of the image runs: ResNet-18 with
# GroupNorm and spatial-softmax pooling, random 84x84 crops in training, centre crop in
# evaluation; ConditionalUnet1D at Diffusion Policy's image width (down_dims 512/1024/2048, as the
# paper's hyperparameter table); flow matching with the paper's To=2, Tp=16, Ta=8, lr 1e-4, wd 1e-6.
#   python -m affordflow.fit --config configs/pusht/image.yaml
#   python -m affordflow.fit --config configs/pusht/image.yaml --config configs/pusht/image_ddpm.yaml
seed_everything: 42
model:
  class_path: affordflow.policies.Policy
  init_args:
    obs_encoder: image
    obs_encoder_kwargs: {crop_shape: [84, 84], feature_dim: 64, num_keypoints: 32}
    network: unet1d
    network_kwargs: {down_dims: [512, 1024, 2048], kernel_size: 5, n_groups: 8}  # Diffusion Policy's image width
    sampler: flow
    sampler_kwargs: {num_inference_steps: 16, solver: euler}
    lr: 1.0e-4
    weight_decay: 1.0e-6
    warmup_steps: 500
data:
  class_path: affordflow.datamodules.pusht.PushTDataModule
  init_args:
    obs_type: image
    n_obs_steps: 2
    horizon: 16
    n_action_steps: 8
    batch_size: 64
    num_workers: 4
trainer:
  max_epochs: 3000
  check_val_every_n_epoch: 50
  gradient_clip_val: 1.0
  callbacks:
    - class_path: affordflow.callbacks.rollout.RolloutCallback
      init_args: {env: pusht, env_kwargs: {obs_type: image}, every_n_epochs: 50, n_episodes: 50, n_envs: 10, max_episode_steps: 300, n_videos: 2}
