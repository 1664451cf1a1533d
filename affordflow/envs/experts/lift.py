"""Scripted Lift expert: waypoints for the OSC_POSE controller from the cube's true pose.

Phases: hover above the cube (gripper open, yaw turned to the cube's nearest face),
descend, close, lift. Each episode draws its own hover height, grasp offset, speed and
action noise from `rng`, so recorded demonstrations differ in more than the cube pose.
"""

from __future__ import annotations

import numpy as np

from affordflow.envs.experts.osc import eef_pose, osc_action, rotation_z, wrap, yaw_of

OPEN, CLOSED = -1.0, 1.0


class LiftExpert:
    def __init__(self, env, rng: np.random.Generator, action_noise: float = 0.05):
        self.env = env
        self.rng = rng
        self.action_noise = action_noise

    def reset(self) -> None:
        sim = self.env.sim_env
        _, self.start_rot = eef_pose(sim, 0)
        self.phase = "hover"
        self.timer = 0
        self.hover_height = self.rng.uniform(0.06, 0.12)
        self.grasp_offset = np.array([*self.rng.uniform(-0.006, 0.006, size=2), self.rng.uniform(-0.012, -0.004)])
        self.lift_height = self.rng.uniform(0.12, 0.2)
        self.speed = self.rng.uniform(0.6, 1.0)
        self.close_steps = int(self.rng.integers(8, 14))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        sim = self.env.sim_env
        cube = obs["object"][:3].astype(np.float64)
        cube_rot = _quat_xyzw_to_mat(obs["object"][3:7])
        eef, _ = eef_pose(sim, 0)
        # turn the fingers to the cube face nearest to their current heading (cube: 90 deg symmetry)
        yaw = wrap(yaw_of(cube_rot) - yaw_of(self.start_rot), np.pi / 2)
        grip_rot = rotation_z(yaw) @ self.start_rot
        grasp = cube + self.grasp_offset
        hover = grasp + [0.0, 0.0, self.hover_height]

        if self.phase == "hover":
            target, gripper = hover, OPEN
            if np.linalg.norm(eef - hover) < 0.015:
                self.phase = "descend"
        if self.phase == "descend":
            target, gripper = grasp, OPEN
            if np.linalg.norm(eef - grasp) < 0.008:
                self.phase, self.timer = "close", 0
        if self.phase == "close":
            target, gripper = grasp, CLOSED
            self.timer += 1
            if self.timer >= self.close_steps:
                self.phase = "lift"
        if self.phase == "lift":
            target, gripper = grasp + [0.0, 0.0, self.lift_height], CLOSED

        action = osc_action(sim, 0, target, grip_rot, gripper, max_speed=self.speed)
        action[:6] += self.rng.normal(0.0, self.action_noise, size=6)
        return np.clip(action, -1.0, 1.0)


def _quat_xyzw_to_mat(quat: np.ndarray) -> np.ndarray:
    from robosuite.utils import transform_utils as T

    return T.quat2mat(np.asarray(quat, dtype=np.float64))
