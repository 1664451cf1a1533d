"""Push-T (gym-pusht) with observations in the convention of Diffusion Policy's dataset.

The dataset `pusht_cchi_v7_replay.zarr` stores, per step, the agent position, 9 block
keypoints and a 96x96 frame; a policy trained on it needs exactly those observations
from the simulator. gym-pusht gives the block pose and 8 corner points instead, so the
9 keypoints are recomputed here from the block pose:

    keypoint_i = R(angle) @ LOCAL_KEYPOINTS[i] + block_position,  R = [[cos, -sin], [sin, cos]]

with the local points fitted by least squares on data/keypoint vs data/state: median
residual 0.0002 px; 62 of the 25,650 frames are off by more than 0.1 px (worst 2.2 px),
nearly all within the first 5 frames of an episode, where the recorded keypoints lag
the recorded state.

Exact reset: in pymunk a body keeps its centre of gravity fixed when its angle is set,
so setting the position first and the angle second (what gym-pusht's `reset_to_state`
does, for legacy reasons) rotates the block's origin away from the requested position.
Here the angle is set first and the position second, which puts the block exactly at
the requested pose.

Initial-state ranges: the paper evaluates Push-T on two sampling ranges of the initial
state (INIT_RANGES): range a, agent x, y in (50, 450), block x, y in (200, 300), angle in
(-pi, pi); range b, the same with block x, y in (100, 400) (gym-pusht's own range). With
`init_range` set, `reset(seed=s)` draws the state uniformly from that range with the env's
seeded RNG and puts it in place by the same exact-state reset as the demonstration
replays; without it, the state is gym-pusht's own draw for seed s (integer positions).
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np

from affordflow.registry import ENVS

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
from gym_pusht.envs.pusht import PushTEnv as _GymPushTEnv  # noqa: E402

# Block-frame coordinates (pixels) of the dataset's 9 keypoints, in the dataset's order.
LOCAL_KEYPOINTS = np.array(
    [
        [9.2697, 90.0411],
        [-60.9834, -1.1867],
        [60.9128, -1.3932],
        [-0.2705, 25.5437],
        [-14.0650, 122.8159],
        [39.0027, 32.8575],
        [-39.9664, 32.7297],
        [-16.8244, 62.8632],
        [23.5415, -1.7002],
    ]
)
SUCCESS_COVERAGE = 0.95  # Diffusion Policy's threshold (also gym-pusht's)
OBS_TYPES = ("keypoint", "image")
#: the paper's initial-state ranges (pixels, radians): (low, high) of the agent's x and y,
#: the block's x and y, and the block's angle
INIT_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "a": {"agent": (50.0, 450.0), "block": (200.0, 300.0), "angle": (-np.pi, np.pi)},
    "b": {"agent": (50.0, 450.0), "block": (100.0, 400.0), "angle": (-np.pi, np.pi)},
}
RANGE_KEYS = ("agent", "block", "angle")


def resolve_init_range(init_range: str | dict | None) -> dict[str, tuple[float, float]] | None:
    """A range name ("a", "b") or an explicit {agent, block, angle: [low, high]} as checked
    (low, high) pairs; keys left out of an explicit range take range b's interval."""
    if init_range is None:
        return None
    if isinstance(init_range, str):
        if init_range not in INIT_RANGES:
            raise ValueError(
                f"pusht init_range {init_range!r} is not a named range; use one of {sorted(INIT_RANGES)} or "
                "an explicit {agent: [low, high], block: [low, high], angle: [low, high]}"
            )
        return dict(INIT_RANGES[init_range])
    if not isinstance(init_range, dict):
        raise ValueError(f"pusht init_range must be a name {sorted(INIT_RANGES)} or a dict, got {init_range!r}")
    unknown = sorted(set(init_range) - set(RANGE_KEYS))
    if unknown:
        raise ValueError(f"pusht init_range has unknown key(s) {unknown}; the keys are {list(RANGE_KEYS)}")
    resolved = dict(INIT_RANGES["b"])
    for key, bounds in init_range.items():
        try:
            low, high = (float(v) for v in bounds)
        except (TypeError, ValueError):
            raise ValueError(f"pusht init_range[{key!r}] must be [low, high], got {bounds!r}") from None
        if not low <= high:
            raise ValueError(f"pusht init_range[{key!r}] must have low <= high, got [{low}, {high}]")
        if key != "angle" and not (0.0 <= low and high <= 512.0):
            raise ValueError(f"pusht init_range[{key!r}] must lie within the 512 px world [0, 512], got [{low}, {high}]")
        resolved[key] = (low, high)
    return resolved


def sample_initial_state(rng: np.random.Generator, init_range: dict[str, tuple[float, float]]) -> np.ndarray:
    """[agent_x, agent_y, block_x, block_y, block_angle] drawn uniformly from `init_range`."""
    agent = rng.uniform(*init_range["agent"], size=2)
    block = rng.uniform(*init_range["block"], size=2)
    angle = rng.uniform(*init_range["angle"])
    return np.array([agent[0], agent[1], block[0], block[1], angle])


def block_keypoints(block_xy: np.ndarray, block_angle: float) -> np.ndarray:
    """(9, 2) keypoints of a block at `block_xy` rotated by `block_angle` (radians)."""
    c, s = np.cos(block_angle), np.sin(block_angle)
    rotation = np.array([[c, -s], [s, c]])
    return LOCAL_KEYPOINTS @ rotation.T + np.asarray(block_xy, dtype=np.float64)


@ENVS.register("pusht")
class PushTEnv(gym.Env):
    """gym-pusht's PushT-v0 with dataset-style observations and an exact state reset.

    Observations (per step):
      obs_type="keypoint": {"keypoint": (18,) float32, "agent_pos": (2,) float32}
      obs_type="image":    {"image": (3, image_size, image_size) float32 in [0, 1], "agent_pos": (2,)}
    Action: target agent position (2,) in pixels of the 512x512 world.
    info: "coverage" (fraction of the goal covered by the block), "score" = min(coverage / 0.95, 1)
    (Diffusion Policy's reward, so the mean of per-episode max scores is DP's "mean score"),
    "success" (coverage > 0.95; the episode terminates then, as in Diffusion Policy).
    `reset(options={"reset_to_state": [agent_x, agent_y, block_x, block_y, block_angle]})`
    starts from that exact state; `reset(seed=s)` from a random state for seed s: drawn from
    `init_range` ("a", "b" or an explicit {agent, block, angle: [low, high]}, see
    INIT_RANGES) when given, else gym-pusht's own draw.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self, obs_type: str = "keypoint", image_size: int = 96, render_size: int = 256,
        init_range: str | dict | None = None,
    ):
        super().__init__()
        self.init_range = resolve_init_range(init_range)
        if obs_type not in OBS_TYPES:
            raise ValueError(f"pusht obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
        if render_size < 96:
            # gym-pusht draws the action marker int(render_size / 96) pixels thick; below 96 that is 0 and OpenCV fails
            raise ValueError(f"pusht render_size must be >= 96 pixels, got {render_size}")
        self.obs_type = obs_type
        self.render_mode = "rgb_array"
        # The class itself, not gym.make: we need its pymunk bodies, and the time limit,
        # order checks and observation history come from MultiStepWrapper.
        self._env = _GymPushTEnv(
            obs_type="state",
            render_mode="rgb_array",
            observation_width=image_size,
            observation_height=image_size,
            visualization_width=render_size,
            visualization_height=render_size,
        )
        agent_space = gym.spaces.Box(0.0, 512.0, shape=(2,), dtype=np.float32)
        if obs_type == "keypoint":
            spaces = {"keypoint": gym.spaces.Box(-512.0, 1024.0, shape=(18,), dtype=np.float32)}
        else:
            spaces = {"image": gym.spaces.Box(0.0, 1.0, shape=(3, image_size, image_size), dtype=np.float32)}
        self.observation_space = gym.spaces.Dict({**spaces, "agent_pos": agent_space})
        self.action_space = gym.spaces.Box(0.0, 512.0, shape=(2,), dtype=np.float32)

    # -- state access -------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """[agent_x, agent_y, block_x, block_y, block_angle in [0, 2 pi)], as data/state."""
        return self._env.get_obs()  # obs_type="state" gives exactly this

    def _set_state_exact(self, state: np.ndarray) -> None:
        env = self._env
        env._setup()  # fresh pymunk space, bodies at rest
        env._last_action = None
        env.agent.position = (float(state[0]), float(state[1]))
        # Angle first: pymunk rotates about the centre of gravity, which would move the
        # block's origin if the position were already set.
        env.block.angle = float(state[4])
        env.block.position = (float(state[2]), float(state[3]))
        env.space.step(env.dt)  # as gym-pusht does after setting a state

    # -- gymnasium API ------------------------------------------------------------
    def _observation(self) -> dict[str, np.ndarray]:
        agent_pos = np.asarray(self._env.agent.position, dtype=np.float32)
        if self.obs_type == "keypoint":
            block = self._env.block
            keypoint = block_keypoints(np.asarray(block.position), block.angle)
            return {"keypoint": keypoint.reshape(-1).astype(np.float32), "agent_pos": agent_pos}
        frame = self._env._render(visualize=False)  # (H, W, 3) uint8 at image_size
        image = np.moveaxis(frame, -1, 0).astype(np.float32) / 255.0
        return {"image": image, "agent_pos": agent_pos}

    def _info(self, coverage: float) -> dict[str, Any]:
        return {
            "coverage": coverage,
            "score": min(coverage / SUCCESS_COVERAGE, 1.0),
            "success": coverage > SUCCESS_COVERAGE,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        state = options.pop("reset_to_state", None)
        if options:
            raise ValueError(f"pusht reset got unknown option(s) {sorted(options)}; the only option is 'reset_to_state'")
        # Seeds gym-pusht's RNG and draws its random initial state.
        self._env.reset(seed=seed)
        if state is None and self.init_range is not None:
            state = sample_initial_state(self.np_random, self.init_range)  # seeded by super().reset
        if state is not None:
            state = np.asarray(state, dtype=np.float64).reshape(-1)
            if state.shape != (5,):
                raise ValueError(
                    "pusht reset_to_state must be [agent_x, agent_y, block_x, block_y, block_angle], "
                    f"got shape {state.shape}"
                )
            self._set_state_exact(state)
        return self._observation(), self._info(float(self._env._get_coverage()))

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (2,):
            raise ValueError(f"pusht action must be a target agent position (2,), got shape {action.shape}")
        _, reward, terminated, truncated, inner_info = self._env.step(action)
        return self._observation(), float(reward), bool(terminated), bool(truncated), self._info(float(inner_info["coverage"]))

    def render(self) -> np.ndarray:
        """(render_size, render_size, 3) uint8 frame, with the last target position marked."""
        return self._env.render()

    def close(self) -> None:
        self._env.close()
