"""Franka Kitchen (gymnasium-robotics `FrankaKitchen-v1`) as an affordflow env.

Action: 9 joint velocities in [-1, 1] (7 arm joints, 2 fingers), as FrankaKitchen-v1;
the simulator scales them by 2 rad/s and integrates one 0.08 s step (12.5 Hz).

Observation (per step, float32):
  "state"        (60,) the D4RL / Diffusion Policy kitchen layout, so that policies
                 trained on the published `kitchen_demos_multitask` arrays run here:
                   [0:9]   robot joint positions (7 arm + 2 fingers, with the env's noise)
                   [9:30]  object joint positions (burner knobs, light, slide cabinet,
                           hinge cabinet, microwave, kettle free joint xyz + quat wxyz)
                   [30:60] goal: zeros except the target values of the 4 tasks at their
                           qpos indices (what D4RL's multi-task kitchen envs append)
  "robot_qpos"   (9,)  = state[0:9]
  "robot_qvel"   (9,)  robot joint velocities
  "object_qpos"  (21,) = state[9:30]
  "ee_pos"       (3,)  end-effector site position (world frame)

Metric (as Diffusion Policy and the paper score it): a sub-task is completed when its
joints come within 0.3 (L2) of the goal, as in D4RL; once completed it stays completed.
Any of the 7 tasks counts, in any order (`tasks`, default all 7). info["n_completed"] is
the count so far, info["score"] = min(n_completed, n_success) / n_success and
info["success"] = n_completed >= n_success (n_success = 4 by default). Diffusion Policy
reports p1..p4 = the fraction of episodes with at least k tasks completed:
`completion_rates(max_scores)` computes them from the per-episode scores (the score never
decreases, so its maximum holds the count), and the mean max score is (p1 + .. + p4) / 4.
The goal part of the state (`goal_tasks`) is separate from the scoring: it stays the 4
tasks of the published demonstrations, which the policies are trained to read.
"""

from __future__ import annotations

import os
from typing import Any, Sequence

# Headless offscreen rendering; must be set before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from affordflow.envs.rendering import FrameRenderer  # noqa: E402
from affordflow.registry import ENVS  # noqa: E402

#: the 4 tasks of the published multi-task demonstrations (their goals fill state[30:60])
TASKS = ("microwave", "kettle", "light switch", "slide cabinet")
N_SUCCESS = 4  # tasks completed for a success (Diffusion Policy's p4)
COMPLETION_THRESHOLD = 0.3  # D4RL's BONUS_THRESH
# qpos indices of each task's joints and their goal values (D4RL / gymnasium-robotics)
TASK_QPOS_INDICES = {
    "bottom burner": np.array([11, 12]),
    "top burner": np.array([15, 16]),
    "light switch": np.array([17, 18]),
    "slide cabinet": np.array([19]),
    "hinge cabinet": np.array([20, 21]),
    "microwave": np.array([22]),
    "kettle": np.array([23, 24, 25, 26, 27, 28, 29]),
}
TASK_GOALS = {
    "bottom burner": np.array([-0.88, -0.01]),
    "top burner": np.array([-0.92, -0.01]),
    "light switch": np.array([-0.69, -0.05]),
    "slide cabinet": np.array([0.37]),
    "hinge cabinet": np.array([0.0, 1.45]),
    "microwave": np.array([-0.75]),
    "kettle": np.array([-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06]),
}
#: every task of the kitchen; any of them counts toward the score
ALL_TASKS = tuple(TASK_GOALS)
CAMERA = {"distance": 2.2, "azimuth": 70.0, "elevation": -35.0, "lookat": (-0.2, 0.5, 2.0)}


def goal_vector(tasks: Sequence[str]) -> np.ndarray:
    """The 30-dim goal D4RL appends to the state: task goal values at their qpos indices."""
    goal = np.zeros(30)
    for task in tasks:
        goal[TASK_QPOS_INDICES[task]] = TASK_GOALS[task]
    return goal


def kitchen_n_success(env_kwargs: dict) -> int:
    """The n_success a KitchenEnv built with `env_kwargs` uses (the default 4 is capped at
    the number of tasks)."""
    n_tasks = len(env_kwargs.get("tasks", ALL_TASKS))
    n_success = env_kwargs.get("n_success", N_SUCCESS)
    return min(int(n_success), n_tasks) if n_success == N_SUCCESS else int(n_success)


def completion_rates(max_scores: Sequence[float], n_success: int = N_SUCCESS) -> dict[str, float]:
    """{"p1": .., "p<n_success>": ..}: the fraction of episodes with at least k tasks completed,
    from per-episode max scores (score = min(n_completed, n_success) / n_success)."""
    counts = np.rint(np.asarray(max_scores, dtype=np.float64) * n_success)
    if counts.size == 0:
        raise ValueError("completion_rates needs at least one episode")
    return {f"p{k}": float((counts >= k).mean()) for k in range(1, n_success + 1)}


def completed_tasks(qpos: np.ndarray, tasks: Sequence[str]) -> list[str]:
    return [
        task
        for task in tasks
        if np.linalg.norm(qpos[TASK_QPOS_INDICES[task]] - TASK_GOALS[task]) < COMPLETION_THRESHOLD
    ]


@ENVS.register("kitchen")
class KitchenEnv(gym.Env):
    """FrankaKitchen-v1 with the D4RL state vector, per-task completion and a cheap renderer.

    `tasks`: the tasks that count (default all 7, any order); `n_success`: completions for
    a success (default 4); `goal_tasks`: whose goals fill state[30:60] (default the 4
    demonstrated ones). `robot_init_noise` (radians, uniform) perturbs the arm's start
    joints per seed; the default 0 starts where D4RL does, so the only randomness is the
    env's observation noise.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(
        self,
        tasks: Sequence[str] = ALL_TASKS,
        render_size: int = 128,
        robot_init_noise: float = 0.0,
        terminate_on_success: bool = True,
        n_success: int = N_SUCCESS,
        goal_tasks: Sequence[str] = TASKS,
    ):
        super().__init__()
        for name, given in (("tasks", tasks), ("goal_tasks", goal_tasks)):
            unknown = [t for t in given if t not in TASK_GOALS]
            if unknown or not given or len(set(given)) != len(given):
                raise ValueError(f"kitchen {name} must be a non-empty subset of {sorted(TASK_GOALS)} without "
                                 f"repeats, got {list(given)}")
        n_success = min(int(n_success), len(tasks)) if n_success == N_SUCCESS else n_success
        if isinstance(n_success, bool) or not isinstance(n_success, int) or not 1 <= n_success <= len(tasks):
            raise ValueError(f"kitchen n_success must be an integer in 1..{len(tasks)} (the number of tasks), "
                             f"got {n_success!r}")
        self.n_success = n_success
        self.goal_tasks = tuple(goal_tasks)
        from gymnasium_robotics.envs.franka_kitchen.kitchen_env import KitchenEnv as _GymKitchenEnv

        self.tasks = tuple(tasks)
        self.render_size = render_size
        self.robot_init_noise = robot_init_noise
        self.terminate_on_success = terminate_on_success
        self.render_mode = "rgb_array"
        # The class, not gym.make: no TimeLimit (MultiStepWrapper owns the horizon) and
        # our own completion bookkeeping.
        self._env = _GymKitchenEnv(tasks_to_complete=list(self.tasks), terminate_on_tasks_completed=False)
        self.model = self._env.model
        self.data = self._env.data
        self._goal = goal_vector(self.goal_tasks)
        self._ee_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        self._renderer: FrameRenderer | None = None
        self._completed: list[str] = []
        box = lambda n: gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)  # noqa: E731
        self.observation_space = gym.spaces.Dict(
            {"state": box(60), "robot_qpos": box(9), "robot_qvel": box(9), "object_qpos": box(21), "ee_pos": box(3)}
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(9,), dtype=np.float32)

    def _observation(self, inner_obs: np.ndarray) -> dict[str, np.ndarray]:
        # inner layout (59,): robot qpos 9, robot qvel 9, object qpos 21, object qvel 20
        robot_qpos, robot_qvel, object_qpos = inner_obs[0:9], inner_obs[9:18], inner_obs[18:39]
        state = np.concatenate([robot_qpos, object_qpos, self._goal])
        return {
            "state": state.astype(np.float32),
            "robot_qpos": robot_qpos.astype(np.float32),
            "robot_qvel": robot_qvel.astype(np.float32),
            "object_qpos": object_qpos.astype(np.float32),
            "ee_pos": self.data.site_xpos[self._ee_site].astype(np.float32),
        }

    def _info(self) -> dict[str, Any]:
        return {
            "tasks_completed": list(self._completed),
            "n_completed": len(self._completed),
            "score": min(len(self._completed), self.n_success) / self.n_success,
            "success": len(self._completed) >= self.n_success,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"kitchen reset takes no options, got {sorted(options)}")
        inner_obs, _ = self._env.reset(seed=seed)
        if self.robot_init_noise > 0:
            qpos, qvel = self.data.qpos.copy(), self.data.qvel.copy()
            qpos[:7] += self.np_random.uniform(-self.robot_init_noise, self.robot_init_noise, size=7)
            self._env.robot_env.set_state(qpos, qvel)
            # recompute the observation: the joint-velocity controller integrates from it
            inner_obs = self._env._get_obs(self._env.robot_env._get_obs())
        self._completed = []
        return self._observation(inner_obs["observation"]), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (9,):
            raise ValueError(f"kitchen action must be 9 joint velocities, got shape {action.shape}")
        inner_obs, _, _, _, _ = self._env.step(action)
        newly = [t for t in completed_tasks(self.data.qpos, self.tasks) if t not in self._completed]
        self._completed.extend(newly)
        info = self._info()
        terminated = self.terminate_on_success and info["success"]
        return self._observation(inner_obs["observation"]), float(len(newly)), terminated, False, info

    def ee_pos(self) -> np.ndarray:
        return self.data.site_xpos[self._ee_site].copy()

    def render(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = FrameRenderer(self.model, self.render_size)
            self._camera = mujoco.MjvCamera()
            self._camera.distance = CAMERA["distance"]
            self._camera.azimuth = CAMERA["azimuth"]
            self._camera.elevation = CAMERA["elevation"]
            self._camera.lookat[:] = CAMERA["lookat"]
        return self._renderer.render(self.data, self._camera)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._env.close()
