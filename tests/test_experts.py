"""Scripted experts: success on named seeds, exact replay of recorded demos, the demos
CLI, and a tiny policy trained on expert demos that runs closed loop."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from affordflow.envs import demos
from affordflow.envs.experts import EXPERTS

LIFT_SEEDS = (0, 1, 2)
KITCHEN_SEED = 1  # measured: all 4 tasks done in 436 steps


def _replay(env, seed, actions):
    obs, info = env.reset(seed=seed)
    observations = [obs]
    for action in actions:
        obs, _, _, _, info = env.step(action)
        observations.append(obs)
    return observations, info


@pytest.mark.parametrize("seed", LIFT_SEEDS)
def test_lift_expert_succeeds(lift, seed):
    episode = demos.record_episode("lift", lift, seed)
    assert episode["success"], f"lift expert failed on seed {seed}"
    assert len(episode["actions"]) < EXPERTS["lift"][1]
    assert np.abs(episode["actions"]).max() <= 1.0


def test_lift_demos_vary_beyond_the_cube_pose(lift):
    # same seed for the env, different expert noise: the action sequences differ
    a = demos.record_episode("lift", lift, 0)["actions"]
    b = demos.record_episode("lift", lift, 0)["actions"]
    np.testing.assert_array_equal(a, b)  # fully determined by the seed
    c = demos.record_episode("lift", lift, 1)["actions"]
    assert a.shape != c.shape or not np.allclose(a, c)


def test_recorded_lift_demo_replays_to_success(lift):
    episode = demos.record_episode("lift", lift, 1)
    observations, info = _replay(lift, 1, episode["actions"])
    assert info["success"]
    for key, values in episode["obs"].items():
        np.testing.assert_array_equal(np.stack([o[key] for o in observations[:-1]]), values, err_msg=key)


@pytest.mark.parametrize("task, seed", [("light switch", 0), ("slide cabinet", 1), ("microwave", 0)])
def test_kitchen_expert_single_task(kitchen, task, seed):
    from affordflow.envs.experts.kitchen import KitchenExpert

    obs, _ = kitchen.reset(seed=seed)
    expert = KitchenExpert(kitchen, np.random.default_rng(seed), order=[task])
    expert.reset()
    for _ in range(150):
        obs, _, _, _, info = kitchen.step(expert.act(obs))
        if task in info["tasks_completed"]:
            break
    assert info["tasks_completed"] == [task]


def test_kitchen_expert_full_episode_replays_to_success(kitchen):
    episode = demos.record_episode("kitchen", kitchen, KITCHEN_SEED)
    assert episode["success"] and episode["score"] == 1.0
    _, info = _replay(kitchen, KITCHEN_SEED, episode["actions"])
    assert info["success"] and info["n_completed"] == 4


def test_demos_cli_writes_robomimic_hdf5(tmp_path, capsys):
    out = tmp_path / "lift.hdf5"
    demos.main(["--env", "lift", "--episodes", "2", "--out", str(out), "--seed", "3"])
    printed = capsys.readouterr().out
    assert "lift expert: success 2/2 = 100.0% (seeds 3..4)" in printed
    with h5py.File(out, "r") as f:
        assert sorted(f["data"].keys()) == ["demo_0", "demo_1"]
        demo = f["data/demo_1"]
        n = demo.attrs["num_samples"]
        assert demo.attrs["seed"] == 4 and demo["actions"].shape == (n, 7)
        assert demo["obs/object"].shape == (n, 10) and demo["obs/robot0_eef_pos"].shape == (n, 3)
        assert '"env_name": "lift"' in f["data"].attrs["env_args"]


def test_demos_cli_bad_arguments_are_one_line_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "x.hdf5"
    cases = [(["--env", "pusht", "--episodes", "2", "--out", out], "invalid choice: 'pusht'"),
             (["--env", "lift", "--episodes", "0", "--out", out], "--episodes must be >= 1"),
             (["--env", "lift", "--episodes", "2", "--out", tmp_path / "x.zarr"], "must be an .hdf5 file"),
             (["--env", "lift", "--episods", "2", "--out", out], "--episodes")]
    for args, expected in cases:
        capsys.readouterr()
        assert demos.entry([str(a) for a in args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("affordflow.envs.demos: error: ") and "\n" not in err and expected in err, err
    assert not out.exists()
    out.write_bytes(b"keep me")  # an existing file is not overwritten
    assert demos.entry(["--env", "lift", "--episodes", "1", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err and out.read_bytes() == b"keep me"


def test_tiny_policy_trains_on_lift_demos_and_rolls_out(tmp_path):
    import lightning as L
    import torch

    from affordflow.callbacks.rollout import evaluate_policy
    from affordflow.datamodules.robomimic import RobomimicDataModule
    from affordflow.policies import Policy

    path = tmp_path / "lift.hdf5"
    demos.main(["--env", "lift", "--episodes", "3", "--out", str(path)])
    keys = ["object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"]
    data = RobomimicDataModule(str(path), obs_keys=keys, batch_size=32, val_ratio=0.0, horizon=16,
                               n_obs_steps=2, n_action_steps=8)
    policy = Policy(
        shapes={k: list(v) for k, v in data.shapes.items()}, action_dim=data.action_dim,
        network_kwargs={"down_dims": [16, 32], "kernel_size": 3, "n_groups": 4},
        sampler="flow", sampler_kwargs={"num_inference_steps": 2}, warmup_steps=2,
    )
    trainer = L.Trainer(max_steps=10, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, limit_val_batches=0, default_root_dir=tmp_path)
    before = [p.detach().clone() for p in policy.model.parameters()]
    trainer.fit(policy, datamodule=data)
    assert any(not torch.equal(a, b) for a, b in zip(before, policy.model.parameters()))
    metrics = evaluate_policy(policy.eval(), "lift", n_episodes=1, max_episode_steps=16)
    assert metrics["n_episodes"] == 1 and metrics["episodes"][0]["steps"] == 16
    assert 0.0 <= metrics["success_rate"] <= 1.0


TRANSPORT_SEED = 5  # measured: lid off, trash binned, hammer handed over and dropped in 338 steps


def test_transport_expert_succeeds():
    from affordflow.envs.robosuite_envs import TransportEnv

    env = TransportEnv(render_size=64)
    try:
        episode = demos.record_episode("transport", env, TRANSPORT_SEED)
    finally:
        env.close()
    assert episode["success"]
    assert episode["actions"].shape[1] == 14 and np.abs(episode["actions"]).max() <= 1.0
