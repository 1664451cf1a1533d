# CPU-sized flow-matching policy on Push-T keypoints: a smaller ConditionalUnet1D and a
# fixed step budget so that it trains in well under an hour on 2 CPU cores.
# Same To=2, Tp=16, Ta=8 as the paper; a higher learning rate for the short schedule.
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
    network_kwargs: {down_dims: [64, 128, 256], kernel_size: 5, n_groups: 8}
    sampler: flow
    sampler_kwargs: {num_inference_steps: 16, solver: euler}
    lr: 3.0e-4
    weight_decay: 1.0e-6
    warmup_steps: 200
    ema_max_decay: 0.999
data:
  class_path: affordflow.datamodules.pusht.PushTDataModule
  init_args:
    obs_type: keypoint
    n_obs_steps: 2
    horizon: 16
    n_action_steps: 8
    batch_size: 128
    num_workers: 0
trainer:
  max_steps: 3000
  max_epochs: -1
  check_val_every_n_epoch: 5
  gradient_clip_val: 1.0
  log_every_n_steps: 20
  callbacks:
    - class_path: affordflow.callbacks.rollout.RolloutCallback
      init_args: {env: pusht, env_kwargs: {obs_type: keypoint}, every_n_epochs: 1000, n_episodes: 20, n_envs: 10, max_episode_steps: 300, n_videos: 2, run_at_fit_end: true}
