"""Turning a desired end-effector pose into a robosuite OSC_POSE action.

robosuite's OSC_POSE controller (input_ref_frame="base") reads, per arm,
    [dx, dy, dz] * 0.05 m  and  [ax, ay, az] * 0.5 rad (axis-angle)
as a pose change expressed in the robot's base frame, with the rotation applied on the
left of the current orientation. A proportional step towards the target, capped at the
controller's range, is therefore: rotate the world-frame position error and the
world-frame rotation error (axis-angle of R_target R_current^T) into the base frame and
divide by the controller's output scale.
"""

from __future__ import annotations

import numpy as np
from robosuite.utils import transform_utils as T

POS_SCALE = 0.05  # metres per unit action (robosuite's default OSC_POSE output_max)
ROT_SCALE = 0.5  # radians per unit action


def eef_pose(sim_env, arm: int) -> tuple[np.ndarray, np.ndarray]:
    """World position (3,) and rotation matrix (3, 3) of robot `arm`'s end-effector site."""
    robot = sim_env.robots[arm]
    site = robot.eef_site_id["right"]
    return sim_env.sim.data.site_xpos[site].copy(), sim_env.sim.data.site_xmat[site].reshape(3, 3).copy()


def base_rotation(sim_env, arm: int) -> np.ndarray:
    controller = sim_env.robots[arm].composite_controller.part_controllers["right"]
    return np.asarray(controller.origin_ori)


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(rotation: np.ndarray, axis: int = 0) -> float:
    """Heading (world z rotation) of one column of a rotation matrix."""
    return float(np.arctan2(rotation[1, axis], rotation[0, axis]))


def wrap(angle: float, period: float) -> float:
    """Angle mapped to [-period/2, period/2)."""
    return float((angle + period / 2) % period - period / 2)


def osc_action(
    sim_env,
    arm: int,
    target_pos: np.ndarray,
    target_rot: np.ndarray,
    gripper: float,
    max_speed: float = 1.0,
    pos_gain: float = 1.0,
    rot_gain: float = 1.0,
) -> np.ndarray:
    """7-dim action moving arm `arm` towards (target_pos, target_rot); gripper +1 closes."""
    pos, rot = eef_pose(sim_env, arm)
    base = base_rotation(sim_env, arm)
    pos_error = base.T @ (np.asarray(target_pos) - pos)
    rot_error = base.T @ T.quat2axisangle(T.mat2quat(np.asarray(target_rot) @ rot.T))
    translation = np.clip(pos_gain * pos_error / POS_SCALE, -max_speed, max_speed)
    rotation = np.clip(rot_gain * rot_error / ROT_SCALE, -1.0, 1.0)
    return np.concatenate([translation, rotation, [gripper]])
