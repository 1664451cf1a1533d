"""robosuite Lift and TwoArmTransport wrappers: spaces, seeding, rendering, errors."""

from __future__ import annotations

import numpy as np
import pytest

from affordflow.envs.multistep import MultiStepWrapper
from affordflow.envs.robosuite_envs import LiftEnv
from affordflow.registry import ENVS


def _episode(env, seed, n_steps=15):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    frames = [obs]
    for _ in range(n_steps):
        obs, *_ = env.step(rng.uniform(-1, 1, size=env.action_space.shape))
        frames.append(obs)
    return {k: np.stack([f[k] for f in frames]) for k in obs}


@pytest.mark.parametrize("name, action_dim, object_dim", [("lift", 7, 10), ("transport", 14, 41)])
def test_spaces_and_robomimic_keys(name, action_dim, object_dim, request):
    env = request.getfixturevalue(name)
    assert ENVS.get(name) is type(env)
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (action_dim,)
    assert obs["object"].shape == (object_dim,)
    assert {"robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"} <= set(obs)
    if name == "transport":
        assert {"robot1_eef_pos", "robot1_eef_quat", "robot1_gripper_qpos"} <= set(obs)
    for key, value in obs.items():
        assert value.dtype == np.float32 and value.shape == env.observation_space[key].shape, key
    assert info == {"success": False, "score": 0.0}
    _, reward, terminated, truncated, info = env.step(np.zeros(action_dim))
    assert reward == 0.0 and not terminated and not truncated and not info["success"]


@pytest.mark.parametrize("name", ["lift", "transport"])
def test_same_seed_same_episode(name, request):
    env = request.getfixturevalue(name)
    first, again, other = _episode(env, 5), _episode(env, 5), _episode(env, 6)
    for key in first:
        np.testing.assert_array_equal(first[key], again[key], err_msg=key)
    assert not np.array_equal(first["object"][0], other["object"][0])  # object placement is seeded


def test_seeding_leaves_global_numpy_rng_alone(lift):
    np.random.seed(123)
    expected = np.random.rand()
    np.random.seed(123)
    lift.reset(seed=9)
    assert np.random.rand() == expected


@pytest.mark.parametrize("name", ["lift", "transport"])
def test_render_is_small_rgb(name, request):
    env = request.getfixturevalue(name)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0


def test_bad_action_shape_is_explained(lift):
    lift.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        lift.step(np.zeros(14))


def test_multistep_wrapper_runs_chunks(lift):
    wrapped = MultiStepWrapper(lift, n_obs_steps=2, n_action_steps=4, max_episode_steps=8)
    obs, _ = wrapped.reset(seed=0)
    assert obs["object"].shape == (2, 10)
    _, _, _, truncated, info = wrapped.step(np.zeros((4, 7)))
    assert info["steps"] == 4 and not truncated


def test_episode_does_not_depend_on_instance_or_history(lift):
    # a fresh instance and one that ran another episode first give the same episode
    _episode(lift, 0, n_steps=40)
    used = _episode(lift, 1)
    fresh_env = LiftEnv(render_size=64)
    try:
        fresh = _episode(fresh_env, 1)
    finally:
        fresh_env.close()
    for key in used:
        np.testing.assert_array_equal(used[key], fresh[key], err_msg=key)
