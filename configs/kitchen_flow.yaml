# Franka Kitchen (4 sub-tasks: microwave, kettle, light switch, slide cabinet): flow policy with the paper's hyperparameters
# (To=2, Tp=16, Ta=8, lr 1e-4, wd 1e-6), ConditionalUnet1D; sampling: Euler integration of the flow-matching ODE with 16 steps.
# Data: Diffusion Policy's kitchen arrays (the D4RL / relay-policy-learning human demos,
# https://diffusion-policy.cs.columbia.edu/data/training/kitchen.zip unpacked under data/).
# Offline alternative: demos of the scripted expert,
#   python -m affordflow.envs.demos --env kitchen --episodes 200 --out data/kitchen_expert.hdf5
# and --data.init_args.path=data/kitchen_expert.hdf5 (then raise the rollout's
# max_episode_steps to 600: the expert is slower than the human demos).
# Observation: robot joints (9) + object joints (21), i.e. state[0:30] of the D4RL vector;
# obs_keys [state] adds the constant 30-dim goal block D4RL appends.
seed_everything: 42
model:
  class_path: affordflow.policies.Policy
  init_args:
    shapes: {robot_qpos: [9], object_qpos: [21]}
    action_dim: 9
    n_obs_steps: 2
    horizon: 16
    n_action_steps: 8
    obs_encoder: lowdim
    network: unet1d
    network_kwargs: {down_dims: [256, 512, 1024], kernel_size: 5, n_groups: 8}
    sampler: flow
    sampler_kwargs: {num_inference_steps: 16, solver: euler}
    lr: 1.0e-4
    weight_decay: 1.0e-6
    warmup_steps: 500
data:
  class_path: affordflow.datamodules.kitchen.KitchenDataModule
  init_args:
    path: data/kitchen/kitchen_demos_multitask
    obs_keys: [robot_qpos, object_qpos]
    n_obs_steps: 2
    horizon: 16
    n_action_steps: 8
    batch_size: 256
    val_ratio: 0.02
    num_workers: 2
trainer:
  max_epochs: 3000
  check_val_every_n_epoch: 50
  gradient_clip_val: 1.0
  callbacks:
    - class_path: affordflow.callbacks.rollout.RolloutCallback
      init_args: {env: kitchen, every_n_epochs: 50, n_episodes: 50, n_envs: 10, max_episode_steps: 280, n_videos: 2, video_fps: 12}
checkpoint:
  every_n_epochs: 50
