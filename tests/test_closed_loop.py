"""The closed-loop engine (affordflow/envs/closed_loop.py): results independent of the
number of sub-envs and of the engine, per-episode policy noise, simulator crashes as
failed episodes, policy errors propagating."""

from __future__ import annotations

import multiprocessing as mp
import os

import gymnasium as gym
import numpy as np
import pytest
import torch

from affordflow.envs.closed_loop import evaluate_policy
from affordflow.policies import Policy
from affordflow.policies.samplers.base import randn
from affordflow.registry import ENVS

MAX_STEPS = 16  # env steps per Push-T test episode: 2 chunks of 8


@pytest.fixture(scope="module")
def tiny_policy():
    """An untrained flow policy of the real class, tiny, 2 Euler steps (noise matters)."""
    torch.manual_seed(0)
    policy = Policy(
        shapes={"keypoint": [18], "agent_pos": [2]}, action_dim=2,
        network_kwargs={"down_dims": [8, 16], "kernel_size": 3, "n_groups": 4},
        sampler_kwargs={"num_inference_steps": 2, "solver": "euler"}, inference_precision="fp32",
    )
    policy.normalizer.fit({"keypoint": torch.rand(64, 18) * 512, "agent_pos": torch.rand(64, 2) * 512,
                           "action": torch.rand(64, 2) * 512})
    return policy.eval()


class Recording:
    """The policy, recording the actions of every episode by its noise generator's seed
    (one generator per episode, so the seed names the episode)."""

    def __init__(self, policy):
        self.policy, self.n_obs_steps, self.n_action_steps = policy, policy.n_obs_steps, policy.n_action_steps
        self.actions: dict[int, list[np.ndarray]] = {}

    def predict_action(self, obs, generator=None):
        actions = self.policy.predict_action(obs, generator=generator)
        for g, row in zip(generator, actions.numpy()):
            self.actions.setdefault(g.initial_seed(), []).append(row)
        return actions


def _run(policy, n_envs=1, engine="sync", **kwargs):
    recording = Recording(policy)
    result = evaluate_policy(recording, "pusht", {"obs_type": "keypoint"}, n_episodes=5, seed=7, n_envs=n_envs,
                             max_episode_steps=MAX_STEPS, vector_env=engine, **kwargs)
    actions = {key: np.stack(rows) for key, rows in recording.actions.items()}
    return result, actions


def _per_episode(result):
    return [(e["seed"], e["steps"], e["success"]) for e in result["episodes"]]


def _scores(result):
    return np.array([[e["max_score"], e["final_score"]] for e in result["episodes"]])


def test_same_seeds_same_episodes_for_any_n_envs_and_engine(tiny_policy):
    reference, reference_actions = _run(tiny_policy)
    assert [e["seed"] for e in reference["episodes"]] == [7, 8, 9, 10, 11]
    assert len(reference_actions) == 5 and all(a.shape == (2, 8, 2) for a in reference_actions.values())
    for n_envs, engine, overlap in [(3, "sync", False), (1, "async", False), (3, "async", False),
                                    (3, "async", True), (4, "async", True)]:
        result, actions = _run(tiny_policy, n_envs, engine, overlap=overlap)
        key = f"{n_envs} envs, {engine}, overlap={overlap}"
        assert _per_episode(result) == _per_episode(reference), key
        assert actions.keys() == reference_actions.keys(), key
        # fp32 kernels may differ in the last bits across batch sizes (module docstring)
        for seed, chunk in actions.items():
            np.testing.assert_allclose(chunk, reference_actions[seed], rtol=1e-5, atol=1e-3, err_msg=key)
        np.testing.assert_allclose(_scores(result), _scores(reference), atol=1e-5, err_msg=key)
        assert result["n_errors"] == 0 and result["timing"]["env_steps"] == 5 * MAX_STEPS


def test_policy_noise_is_seeded_per_episode(tiny_policy):
    _, first = _run(tiny_policy, 3)
    _, again = _run(tiny_policy, 3)
    assert first.keys() == again.keys()
    for seed in first:  # repeatable
        np.testing.assert_array_equal(first[seed], again[seed])
    _, other = _run(tiny_policy, 3, noise_seed=1)  # same initial conditions, other policy noise
    assert not other.keys() & first.keys()
    first_chunks = np.stack([first[s][0] for s in sorted(first)])
    other_chunks = np.stack([other[s][0] for s in sorted(other)])
    assert np.abs(first_chunks - other_chunks).max() > 1.0  # pixels


def test_per_row_generators_draw_each_row_alone():
    like = torch.zeros(1)
    both = randn((2, 4, 3), like, [torch.Generator().manual_seed(1), torch.Generator().manual_seed(2)])
    alone = randn((1, 4, 3), like, [torch.Generator().manual_seed(2)])
    torch.testing.assert_close(both[1:], alone, rtol=0, atol=0)
    with pytest.raises(ValueError, match="one per row"):
        randn((2, 4, 3), like, [torch.Generator()])


class CrashyEnv(gym.Env):
    """A 1-D env whose simulator crashes: in reset for seeds = 1 (mod 5), at step 3 for
    seeds = 2 (mod 5); for seeds = 3 (mod 5) it kills its process at step 3 when
    `hard_crash` (only for the async engine's workers). Score = steps taken / 10."""

    hard_crash = False

    def __init__(self):
        self.observation_space = gym.spaces.Dict({"x": gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)})
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        self.seed_, self.t = seed, 0
        if seed % 5 == 1:
            raise RuntimeError(f"simulator exploded at reset (seed {seed})")
        return {"x": np.zeros(1, np.float32)}, {"score": 0.0, "success": False}

    def step(self, action):
        self.t += 1
        if self.seed_ % 5 == 2 and self.t == 3:
            raise FloatingPointError("simulator diverged")
        if self.hard_crash and self.seed_ % 5 == 3 and self.t == 3:
            os._exit(3)  # as a segfault would
        return {"x": np.full(1, self.t / 10, np.float32)}, 0.0, False, False, {"score": self.t / 10, "success": False}

    def render(self):
        return np.zeros((8, 8, 3), np.uint8)


class ConstantPolicy:
    """predict_action(obs) with no generator argument; optionally raises a config bug."""

    n_obs_steps, n_action_steps = 1, 2

    def __init__(self, error: Exception | None = None):
        self.error = error

    def predict_action(self, obs):
        if self.error is not None:
            raise self.error
        return np.zeros((len(obs["x"]), self.n_action_steps, 1), np.float32)


@pytest.fixture
def crashy_env():
    name = "test_crashy"
    ENVS.register(name)(CrashyEnv)
    yield name
    ENVS._classes.pop(name)  # keep the registry (and the contract tests over it) clean


@pytest.mark.parametrize("engine,overlap", [("sync", False), ("async", False), ("async", True)])
def test_simulator_crash_is_a_failed_episode(crashy_env, engine, overlap):
    done = []
    result = evaluate_policy(ConstantPolicy(), crashy_env, n_episodes=6, seed=0, n_envs=2, max_episode_steps=6,
                             vector_env=engine, overlap=overlap, on_episode_end=lambda n, total, e: done.append(e["episode"]))
    episodes = result["episodes"]
    assert sorted(done) == list(range(6))
    assert "exploded at reset" in episodes[1]["error"] and episodes[1]["error"].startswith("RuntimeError")
    assert episodes[2]["error"] == "FloatingPointError: simulator diverged" and episodes[2]["steps"] == 2
    assert episodes[2]["max_score"] == 0.0 and not episodes[2]["success"]
    for index in (0, 3, 4, 5):  # the episodes after a crash run on a rebuilt env
        assert "error" not in episodes[index] and episodes[index]["steps"] == 6
        assert episodes[index]["max_score"] == pytest.approx(0.6)
    assert result["n_errors"] == 2 and result["mean_max_score"] == pytest.approx(0.4)
    assert not mp.active_children()


@pytest.mark.parametrize("overlap", [False, True])
def test_async_survives_a_simulator_that_kills_its_worker(crashy_env, monkeypatch, overlap):
    monkeypatch.setattr(CrashyEnv, "hard_crash", True)
    result = evaluate_policy(ConstantPolicy(), crashy_env, n_episodes=6, seed=0, n_envs=2, max_episode_steps=6,
                             vector_env="async", overlap=overlap)
    episodes = result["episodes"]
    assert episodes[3]["error"] == "the env's worker process died (exit code 3)" and episodes[3]["max_score"] == 0
    assert [("error" in e) for e in episodes] == [False, True, True, True, False, False]
    assert episodes[4]["max_score"] == pytest.approx(0.6) and episodes[5]["max_score"] == pytest.approx(0.6)
    assert not mp.active_children()


@pytest.mark.parametrize("engine,overlap", [("sync", False), ("async", False), ("async", True)])
def test_policy_errors_propagate(crashy_env, engine, overlap):
    with pytest.raises(KeyError, match="no such key"):
        evaluate_policy(ConstantPolicy(KeyError("no such key")), crashy_env, n_episodes=3, seed=0, n_envs=2,
                        max_episode_steps=4, vector_env=engine, overlap=overlap)
    assert not mp.active_children()  # the workers were shut down


def test_async_videos_threads_and_bad_engine(tiny_policy):
    threads = torch.get_num_threads()
    result = evaluate_policy(tiny_policy, "pusht", {"obs_type": "keypoint", "render_size": 96}, n_episodes=2,
                             n_envs=2, max_episode_steps=8, n_videos=1, vector_env="async", overlap=True)
    assert len(result["videos"]) == 1 and len(result["videos"][0]) == 9  # reset frame + 8 steps
    assert result["videos"][0][0].shape == (96, 96, 3)
    assert torch.get_num_threads() == threads  # the engine's policy_threads are undone
    with pytest.raises(ValueError, match="vector_env must be one of"):
        evaluate_policy(tiny_policy, "pusht", n_episodes=1, vector_env="threads")
    with pytest.raises(ValueError, match="overlap=True needs"):
        evaluate_policy(tiny_policy, "pusht", n_episodes=1, overlap=True)
