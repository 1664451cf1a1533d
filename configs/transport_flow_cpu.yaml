# CPU-sized flow-matching policy, Robomimic Transport on the scripted expert's demos.
# A smaller ConditionalUnet1D and a fixed step budget that trains in well under an hour on
# 2 CPU cores; same To=2, Tp=16, Ta=8 as the paper, a higher learning rate for the short
# schedule. Make the demonstrations first (offline, scripted expert):
#   python -m affordflow.envs.demos --env transport --episodes 100 --out data/transport_expert.hdf5
seed_everything: 42
model:
  class_path: affordflow.policies.Policy
  init_args:
    shapes: {object: [41], robot0_eef_pos: [3], robot0_eef_quat: [4], robot0_gripper_qpos: [2], robot1_eef_pos: [3], robot1_eef_quat: [4], robot1_gripper_qpos: [2]}
    action_dim: 14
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
  class_path: affordflow.datamodules.robomimic.RobomimicDataModule
  init_args:
    path: data/transport_expert.hdf5
    obs_keys: [object, robot0_eef_pos, robot0_eef_quat, robot0_gripper_qpos, robot1_eef_pos, robot1_eef_quat, robot1_gripper_qpos]
    n_obs_steps: 2
    horizon: 16
    n_action_steps: 8
    batch_size: 128
    val_ratio: 0.05
    num_workers: 0
trainer:
  max_steps: 3000
  max_epochs: -1
  check_val_every_n_epoch: 10
  gradient_clip_val: 1.0
  log_every_n_steps: 20
  callbacks:
    - class_path: affordflow.callbacks.rollout.RolloutCallback
      init_args: {env: transport, every_n_epochs: 1000, n_episodes: 10, n_envs: 5, max_episode_steps: 800, n_videos: 2, video_fps: 20, run_at_fit_end: true}
