"""robosuite `Lift` and `TwoArmTransport` (robomimic's tasks) as affordflow envs.

Both use Panda arms with robosuite 1.5's BASIC composite controller, i.e. one OSC_POSE
controller per arm: each arm's action is 7 numbers in [-1, 1],
    [dx, dy, dz] (x 0.05 m), [dax, day, daz] (axis-angle, x 0.5 rad), gripper (+1 closes),
deltas in the robot base frame, at 20 Hz. Transport's action is [arm 0 (7), arm 1 (7)].

Observations are state only and use robomimic's hdf5 key names, so policies trained on
the published robomimic low-dim datasets and on our expert demos see the same thing:
"object" (robosuite's object-state vector) and every per-robot proprioceptive key
("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "robot0_joint_pos", ...).
info["success"] is robosuite's `_check_success()`, info["score"] 1.0 / 0.0.

Seeding: robosuite draws object placements and joint noise from numpy's global RNG, so
each episode gets its own global-RNG stream (seeded from `reset(seed=s)`), swapped in
around every robosuite call and swapped out afterwards; the gripper's integrated
command is zeroed at reset. The same seed gives the same initial state and, for the
same actions, the same episode.
"""

from __future__ import annotations

import os
from typing import Any

# robosuite picks an OpenGL backend at import; headless rendering needs EGL (or osmesa).
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from affordflow.envs.rendering import FrameRenderer  # noqa: E402
from affordflow.registry import ENVS  # noqa: E402

CONTROL_FREQ = 20
MODEL_SEED = 0


def _make_robosuite(env_name: str, **kwargs: Any):
    import logging

    import robosuite

    # robosuite logs a warning per missing optional macro file / mink import; keep errors
    logging.getLogger("robosuite_logs").setLevel(logging.ERROR)
    controller = robosuite.load_composite_controller_config(controller="BASIC", robot="Panda")
    return robosuite.make(
        env_name,
        controller_configs=controller,
        has_renderer=False,
        has_offscreen_renderer=False,  # we render with our own low-cost mujoco.Renderer
        use_camera_obs=False,
        use_object_obs=True,
        reward_shaping=False,
        control_freq=CONTROL_FREQ,
        ignore_done=True,  # the time limit is MultiStepWrapper's
        hard_reset=False,  # keep one compiled model: much faster resets, renderer stays valid
        **kwargs,
    )


class RobosuiteEnv(gym.Env):
    """A robosuite task with robomimic-style state observations (see module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ}

    def __init__(self, env_name: str, robots: Any, render_size: int, camera: str, **robosuite_kwargs: Any):
        super().__init__()
        self.env_name = env_name
        self.render_size = render_size
        self.camera = camera
        self.render_mode = "rgb_array"
        # the model itself is randomized when built (e.g. Lift's cube size): build it under a
        # fixed seed so that every instance simulates the same objects
        saved = np.random.get_state()
        np.random.seed(MODEL_SEED)
        try:
            self._env = _make_robosuite(env_name, robots=robots, **robosuite_kwargs)
            first = self._convert(self._env.reset())  # only for the observation shapes
        finally:
            np.random.set_state(saved)
        self._episode_rng = np.random.RandomState(MODEL_SEED)  # replaced at every reset
        self._renderer: FrameRenderer | None = None
        low, high = self._env.action_spec
        self.action_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(
            {k: gym.spaces.Box(-np.inf, np.inf, shape=v.shape, dtype=np.float32) for k, v in first.items()}
        )

    @property
    def sim_env(self):
        """The robosuite environment (privileged state for scripted experts)."""
        return self._env

    @staticmethod
    def _convert(raw: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        obs = {"object": np.asarray(raw["object-state"], dtype=np.float32).reshape(-1)}
        for key, value in raw.items():
            # the "<robot>_proprio-state" concatenations duplicate the per-key entries
            if key.startswith("robot") and not key.endswith("proprio-state"):
                obs[key] = np.asarray(value, dtype=np.float32).reshape(-1)
        return obs

    def _with_episode_rng(self, call):
        saved = np.random.get_state()
        np.random.set_state(self._episode_rng.get_state())
        try:
            return call()
        finally:
            self._episode_rng.set_state(np.random.get_state())
            np.random.set_state(saved)

    def _info(self) -> dict[str, Any]:
        success = bool(self._env._check_success())
        return {"success": success, "score": float(success)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"{self.env_name} reset takes no options, got {sorted(options)}")
        # robosuite draws from numpy's global RNG (placements at reset, a little during
        # steps): give each episode its own global-RNG stream, swapped in around every call
        self._episode_rng = np.random.RandomState(int(self.np_random.integers(2**31 - 1)))
        raw = self._with_episode_rng(self._env.reset)
        # robosuite's Panda gripper integrates its commands in `current_action` and keeps
        # it across (soft) resets: without this, an episode depends on the one before
        for robot in self._env.robots:
            for gripper in robot.gripper.values():
                gripper.current_action = np.zeros(gripper.dof)
        return self._convert(raw), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"{self.env_name} action must have shape {self.action_space.shape} "
                f"(7 OSC_POSE + gripper numbers per arm), got {action.shape}"
            )
        raw, reward, _, _ = self._with_episode_rng(lambda: self._env.step(np.clip(action, -1.0, 1.0)))
        info = self._info()
        return self._convert(raw), float(reward), info["success"], False, info

    def render(self) -> np.ndarray:
        sim = self._env.sim
        if self._renderer is None:
            self._renderer = FrameRenderer(sim.model._model, self.render_size)
        return self._renderer.render(sim.data._data, self.camera)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._env.close()


@ENVS.register("lift")
class LiftEnv(RobosuiteEnv):
    """Lift the cube above the table with one Panda (robomimic "lift")."""

    def __init__(self, render_size: int = 128, camera: str = "agentview"):
        super().__init__("Lift", robots="Panda", render_size=render_size, camera=camera)


@ENVS.register("transport")
class TransportEnv(RobosuiteEnv):
    """Two Pandas facing each other hand a hammer over a bin (robomimic "transport").

    Arm 0 takes the lid off its bin, picks the payload (hammer) and hands it over /
    places it in the target bin on arm 1's side; arm 1 throws the trash cube from the
    target bin into the trash bin. Success: payload in the target bin and trash in the
    trash bin.
    """

    def __init__(self, render_size: int = 128, camera: str = "frontview"):
        super().__init__(
            "TwoArmTransport",
            robots=["Panda", "Panda"],
            env_configuration="opposed",
            render_size=render_size,
            camera=camera,
        )
