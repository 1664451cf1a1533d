# DDPM policy on Push-T keypoints (Diffusion Policy's setup): 100 training timesteps,
# squared-cosine schedule, epsilon prediction; sampled with all 100 steps.
seed_everything: 42
model:
  class_path: affordflow.policies.Policy
  init_args:
    shapes: {keypoint: [18], agent_pos: [2]}
    action_dim: 2
    n_obs_steps: 2
    horizon: 16
    n_action_steps: 8
    obs_encoder: lowdim
    network: unet1d
    network_kwargs: {down_dims: [256, 512, 1024], kernel_size: 5, n_groups: 8}
    sampler: ddpm
    sampler_kwargs: {num_train_timesteps: 100, num_inference_steps: 100}
    lr: 1.0e-4
    weight_decay: 1.0e-6
    warmup_steps: 500
data:
  class_path: affordflow.datamodules.pusht.PushTDataModule
  init_args:
    obs_type: keypoint
    n_obs_steps: 2
    horizon: 16
    n_action_steps: 8
    batch_size: 256
    num_workers: 2
trainer:
  max_epochs: 3000
  check_val_every_n_epoch: 50
  gradient_clip_val: 1.0
  callbacks:
    - class_path: affordflow.callbacks.rollout.RolloutCallback
      init_args: {env: pusht, env_kwargs: {obs_type: keypoint}, every_n_epochs: 50, n_episodes: 50, n_envs: 10, max_episode_steps: 300, n_videos: 2}
checkpoint:
  every_n_epochs: 50
