"""Push-T initial-state ranges a and b (the paper's protocol), named and explicit."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils import seeding

from affordflow.envs.pusht import INIT_RANGES, PushTEnv, resolve_init_range, sample_initial_state
from affordflow.registry import ENVS


def _drawn(seed: int, name_or_range) -> np.ndarray:
    """The state `reset(seed=seed)` draws: the same generator gymnasium seeds the env with."""
    return sample_initial_state(seeding.np_random(seed)[0], resolve_init_range(name_or_range))


def test_named_ranges_are_the_papers():
    assert INIT_RANGES["a"] == {"agent": (50.0, 450.0), "block": (200.0, 300.0), "angle": (-np.pi, np.pi)}
    assert INIT_RANGES["b"] == {"agent": (50.0, 450.0), "block": (100.0, 400.0), "angle": (-np.pi, np.pi)}


@pytest.mark.parametrize("name", ["a", "b"])
def test_states_lie_in_their_range_and_are_put_exactly(name):
    env = ENVS.build("pusht", {"init_range": name})
    reference = PushTEnv()
    states = np.stack([_drawn(seed, name) for seed in range(300)])
    bounds = INIT_RANGES[name]
    for column, key in ((0, "agent"), (1, "agent"), (2, "block"), (3, "block"), (4, "angle")):
        lo, hi = bounds[key]
        assert states[:, column].min() >= lo and states[:, column].max() <= hi
        # spread over the whole interval, not a corner of it
        assert states[:, column].min() < lo + 0.1 * (hi - lo) and states[:, column].max() > hi - 0.1 * (hi - lo)
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        # the same exact-state reset as a demonstration replay: identical observation
        want, _ = reference.reset(options={"reset_to_state": states[seed]})
        for key in obs:
            np.testing.assert_array_equal(obs[key], want[key])
        state = env.get_state()
        if np.linalg.norm(states[seed, :2] - states[seed, 2:4]) > 120:  # no contact in the settling step
            np.testing.assert_allclose(state[:4], states[seed, :4], atol=1e-6)
            assert np.cos(state[4] - states[seed, 4]) == pytest.approx(1.0, abs=1e-9)


def test_range_a_is_narrower_than_b_and_seeds_repeat():
    a = np.stack([_drawn(seed, "a") for seed in range(200)])
    b = np.stack([_drawn(seed, "b") for seed in range(200)])
    assert np.abs(a[:, 2:4] - 250).max() <= 50 and np.abs(b[:, 2:4] - 250).max() > 100
    env = PushTEnv(init_range="a")
    first, _ = env.reset(seed=11)
    env.step(np.array([100.0, 100.0]))
    again, _ = env.reset(seed=11)
    other, _ = env.reset(seed=12)
    np.testing.assert_array_equal(first["keypoint"], again["keypoint"])
    assert not np.allclose(first["keypoint"], other["keypoint"])
    # reset_to_state still wins over the range
    env.reset(seed=3, options={"reset_to_state": [60.0, 60.0, 256.0, 256.0, 0.5]})
    np.testing.assert_allclose(env.get_state()[2:4], [256.0, 256.0], atol=1e-6)


def test_explicit_range_and_defaults_from_range_b():
    env = PushTEnv(init_range={"block": [250, 250], "angle": [0.25, 0.25]})
    assert env.init_range["agent"] == INIT_RANGES["b"]["agent"]
    env.reset(seed=5)
    state = env.get_state()
    np.testing.assert_allclose(state[2:4], [250.0, 250.0], atol=1e-6)
    assert state[4] == pytest.approx(0.25)
    agent = _drawn(5, {"block": [250, 250], "angle": [0.25, 0.25]})[:2]
    np.testing.assert_allclose(state[:2], agent, atol=1e-6)


@pytest.mark.parametrize(
    "init_range, message",
    [
        ("c", "not a named range"),
        ({"blok": [1, 2]}, "unknown key"),
        ({"block": [300, 200]}, "low <= high"),
        ({"block": [100]}, r"must be \[low, high\]"),
        ({"agent": [-10, 100]}, "512 px world"),
        (3, "must be a name"),
    ],
)
def test_bad_ranges_are_clear_errors(init_range, message):
    with pytest.raises(ValueError, match=message):
        PushTEnv(init_range=init_range)
