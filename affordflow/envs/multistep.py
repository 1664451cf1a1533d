"""Observation history and action-chunk execution for closed-loop policies.

Every affordflow env is a gymnasium.Env whose observation is a dict of per-step
arrays (keys as in the matching dataset) and whose `info` carries
    "score":   float, the task's progress metric at this step (Push-T coverage,
               fraction of kitchen sub-tasks done, 1.0/0.0 for binary tasks),
    "success": bool.
This wrapper turns such an env into one a policy can drive: observations come as the
last `n_obs_steps` frames stacked on a leading time axis (the first frame repeated at
reset, as the datasets pad), and `step` takes a chunk of actions (Ta, action_dim) and
executes them one by one, stopping early when the episode ends.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np


class MultiStepWrapper(gym.Wrapper):
    def __init__(
        self,
        env: gym.Env,
        n_obs_steps: int,
        n_action_steps: int,
        max_episode_steps: int,
        record_frames: bool = False,
    ):
        super().__init__(env)
        if n_obs_steps < 1 or n_action_steps < 1:
            raise ValueError(f"n_obs_steps and n_action_steps must be >= 1, got {n_obs_steps}, {n_action_steps}")
        self.n_obs_steps = n_obs_steps
        self.n_action_steps = n_action_steps
        self.max_episode_steps = max_episode_steps
        self.record_frames = record_frames
        self.frames: list[np.ndarray] = []
        self._history: deque = deque(maxlen=n_obs_steps)
        self._steps = 0
        self._max_score = 0.0
        self._success = False
        single = env.observation_space
        self.observation_space = gym.spaces.Dict(
            {
                key: gym.spaces.Box(
                    low=np.repeat(space.low[None], n_obs_steps, axis=0),
                    high=np.repeat(space.high[None], n_obs_steps, axis=0),
                    dtype=space.dtype,
                )
                for key, space in single.spaces.items()
            }
        )
        inner = env.action_space
        self.action_space = gym.spaces.Box(
            low=np.repeat(inner.low[None], n_action_steps, axis=0),
            high=np.repeat(inner.high[None], n_action_steps, axis=0),
            dtype=inner.dtype,
        )

    def _stacked(self) -> dict[str, np.ndarray]:
        return {key: np.stack([obs[key] for obs in self._history]) for key in self._history[0]}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._history.clear()
        for _ in range(self.n_obs_steps):
            self._history.append(obs)
        self._steps = 0
        # Max score and success count the steps the policy took, not the initial state
        # (Diffusion Policy's Push-T "mean score" is the max over step rewards).
        self._max_score = 0.0
        self._success = False
        self.frames = [self.env.render()] if self.record_frames else []
        return self._stacked(), self._summary(info)

    def _summary(self, info: dict[str, Any]) -> dict[str, Any]:
        info = dict(info)
        info["max_score"] = self._max_score
        info["success"] = self._success
        info["steps"] = self._steps
        return info

    def step(self, actions: np.ndarray):
        actions = np.asarray(actions)
        if actions.ndim == 1:
            actions = actions[None]
        total_reward = 0.0
        terminated = truncated = False
        info: dict[str, Any] = {}
        for action in actions:
            obs, reward, terminated, truncated, info = self.env.step(action)
            self._history.append(obs)
            self._steps += 1
            total_reward += float(reward)
            self._max_score = max(self._max_score, float(info.get("score", reward)))
            self._success = self._success or bool(info.get("success", False))
            if self.record_frames:
                self.frames.append(self.env.render())
            if self._steps >= self.max_episode_steps:
                truncated = True
            if terminated or truncated:
                break
        return self._stacked(), total_reward, terminated, truncated, self._summary(info)
