# Robomimic Transport (two Pandas, OSC_POSE, proficient-human demos): ddim policy with the paper's hyperparameters
# (To=2, Tp=16, Ta=8, lr 1e-4, wd 1e-6), ConditionalUnet1D; sampling: DDIM, 8 steps.
# Data: robomimic's Transport proficient-human low-dim demos
# (python -m robomimic.scripts.download_datasets --tasks transport --dataset_types ph --hdf5_types low_dim,
# or Diffusion Policy's robomimic_lowdim.zip), in robomimic's hdf5 layout.
# Offline alternative: python -m affordflow.envs.demos --env transport --episodes 200 --out data/transport_expert.hdf5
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
    network_kwargs: {down_dims: [256, 512, 1024], kernel_size: 5, n_groups: 8}
    sampler: ddim
    sampler_kwargs: {num_train_timesteps: 100, num_inference_steps: 8}
    lr: 1.0e-4
    weight_decay: 1.0e-6
    warmup_steps: 500
data:
  class_path: affordflow.datamodules.robomimic.RobomimicDataModule
  init_args:
    path: data/robomimic/datasets/transport/ph/low_dim.hdf5
    obs_keys: [object, robot0_eef_pos, robot0_eef_quat, robot0_gripper_qpos, robot1_eef_pos, robot1_eef_quat, robot1_gripper_qpos]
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
      init_args: {env: transport, every_n_epochs: 50, n_episodes: 50, n_envs: 10, max_episode_steps: 700, n_videos: 2, video_fps: 20}
checkpoint:
  every_n_epochs: 50
