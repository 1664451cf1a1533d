"""Franka Kitchen env wrapper: spaces, seeding, task-completion metric, rendering."""

from __future__ import annotations

import numpy as np
import pytest

from affordflow.envs.kitchen import TASK_GOALS, TASK_QPOS_INDICES, TASKS, KitchenEnv, goal_vector
from affordflow.envs.multistep import MultiStepWrapper
from affordflow.registry import ENVS


@pytest.fixture
def env(kitchen):
    return kitchen  # the module's shared FrankaKitchen env (tests/conftest.py)


def _rollout(env, seed, n_steps=30):
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-0.5, 0.5, size=(n_steps, 9))
    frames = [obs]
    for action in actions:
        obs, *_ = env.step(action)
        frames.append(obs)
    return {k: np.stack([f[k] for f in frames]) for k in obs}


def test_registered_and_spaces(env):
    assert ENVS.get("kitchen") is KitchenEnv
    obs, info = env.reset(seed=0)
    assert set(obs) == set(env.observation_space.spaces)
    for key, value in obs.items():
        assert value.dtype == np.float32 and value.shape == env.observation_space[key].shape, key
    assert obs["state"].shape == (60,)
    np.testing.assert_array_equal(obs["state"][:9], obs["robot_qpos"])
    np.testing.assert_array_equal(obs["state"][9:30], obs["object_qpos"])
    np.testing.assert_allclose(obs["state"][30:], goal_vector(TASKS))
    assert info == {"tasks_completed": [], "n_completed": 0, "score": 0.0, "success": False}
    obs, reward, terminated, truncated, info = env.step(np.zeros(9, dtype=np.float32))
    assert env.action_space.shape == (9,) and reward == 0.0 and not terminated and not truncated


def test_same_seed_same_episode_and_other_seed_differs(env):
    first, again, other = _rollout(env, 3), _rollout(env, 3), _rollout(env, 4)
    for key in first:
        np.testing.assert_array_equal(first[key], again[key])
    # the observation noise (and the random actions) depend on the seed
    assert not np.array_equal(first["robot_qpos"], other["robot_qpos"])


def test_robot_init_noise_changes_start_per_seed():
    env = KitchenEnv(robot_init_noise=0.05)
    try:
        a, _ = env.reset(seed=1)
        b, _ = env.reset(seed=1)
        c, _ = env.reset(seed=2)
        np.testing.assert_array_equal(a["robot_qpos"], b["robot_qpos"])
        assert np.abs(a["robot_qpos"][:7] - c["robot_qpos"][:7]).max() > 0.01
    finally:
        env.close()


def test_completion_metric_counts_tasks_once(env):
    env.reset(seed=0)
    qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()
    qpos[TASK_QPOS_INDICES["microwave"]] = TASK_GOALS["microwave"]
    qpos[TASK_QPOS_INDICES["slide cabinet"]] = TASK_GOALS["slide cabinet"]
    env._env.robot_env.set_state(qpos, qvel)
    _, reward, terminated, _, info = env.step(np.zeros(9))
    assert reward == 2.0 and info["n_completed"] == 2 and info["score"] == 0.5 and not info["success"]
    assert sorted(info["tasks_completed"]) == ["microwave", "slide cabinet"]
    # closing the microwave again does not un-complete it (D4RL semantics)
    qpos = env.data.qpos.copy()
    qpos[TASK_QPOS_INDICES["microwave"]] = 0.0
    env._env.robot_env.set_state(qpos, env.data.qvel.copy())
    _, reward, _, _, info = env.step(np.zeros(9))
    assert reward == 0.0 and info["n_completed"] == 2
    qpos = env.data.qpos.copy()
    for task in ("kettle", "light switch"):
        qpos[TASK_QPOS_INDICES[task]] = TASK_GOALS[task]
    env._env.robot_env.set_state(qpos, env.data.qvel.copy())
    _, reward, terminated, _, info = env.step(np.zeros(9))
    assert info["success"] and info["score"] == 1.0 and terminated


def test_render_is_small_rgb(env):
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0


def test_bad_inputs_are_explained(env):
    with pytest.raises(ValueError, match="9 joint velocities"):
        env.reset(seed=0)
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="subset of"):
        KitchenEnv(tasks=["microwave", "dishwasher"])


def test_multistep_wrapper_runs_chunks(env):
    wrapped = MultiStepWrapper(env, n_obs_steps=2, n_action_steps=8, max_episode_steps=16)
    obs, info = wrapped.reset(seed=0)
    assert obs["state"].shape == (2, 60) and info["max_score"] == 0.0
    obs, _, _, truncated, info = wrapped.step(np.zeros((8, 9)))
    assert obs["state"].shape == (2, 60) and info["steps"] == 8 and not truncated
    _, _, _, truncated, info = wrapped.step(np.zeros((8, 9)))
    assert truncated and info["steps"] == 16
