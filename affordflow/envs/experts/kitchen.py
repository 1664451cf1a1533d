"""Scripted Franka Kitchen expert: microwave, kettle, light switch, slide cabinet.

The arm is driven in joint velocity (the env's action) towards end-effector poses:
each step a "carrot" pose moves at a bounded speed along the current segment of a
waypoint path, damped-least-squares IK on the `end_effector` site (warm-started at the
measured joints, with a null-space pull towards a comfortable posture) turns the carrot
into joint targets, and a PI law on the joint error gives the velocity command (the
integral cancels the sag of the position-servoed joints under gravity).

Between sub-tasks the arm returns in joint space to its start posture, and each
sub-task is planned from the privileged state at that moment: microwave - grasp the
handle and follow its opening arc (forward kinematics of the door joint), the hand
turning with the door; kettle - hook the closed fingers under the handle's arch, lift
and carry it to the top-left burner (with an extra IK row keeping the forearm above the
counter); light switch and slide cabinet - push them with the closed fingers. Every
episode draws its own task order, small waypoint offsets, speeds and action noise from
`rng`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from affordflow.envs.kitchen import TASKS

OPEN, CLOSED = 1.0, -1.0  # finger joint velocity commands
DT = 0.08  # env step, seconds
VELOCITY_SCALE = 2.0  # rad/s per unit action
# gripper pointing forward (+y), fingers closing along world x, "up" of the hand along z
FORWARD = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
JOINT_STEP = 0.15
FOREARM_MIN_Z = 1.93  # the robot's mounting counter top is at z = 1.8  # rad per step of a joint-space transit
KETTLE_GOAL = np.array([-0.23, 0.75, 1.62])  # kettle body position of the "kettle" task goal
NOMINAL_POSTURE = np.array([0.0, -1.0, 0.0, -2.3, 0.0, 1.8, 0.8])


def rotation_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Axis-angle (3,) of a rotation matrix."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation).reshape(-1))
    vector = np.zeros(3)
    mujoco.mju_quat2Vel(vector, quat, 1.0)
    return vector


def rotation_from_vector(vector: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(vector)
    if angle < 1e-9:
        return np.eye(3)
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, vector / angle, angle)
    matrix = np.zeros(9)
    mujoco.mju_quat2Mat(matrix, quat)
    return matrix.reshape(3, 3)


@dataclass
class Waypoint:
    pos: np.ndarray | None  # None for a joint-space move
    rot: np.ndarray | None
    gripper: float
    speed: float = 0.03  # carrot speed, metres per step
    tolerance: float = 0.02  # distance at which the waypoint counts as reached
    hold: int = 0  # extra steps to stay once reached (e.g. while the fingers close)
    patience: int = 12  # steps to wait for the hand once the carrot is there; then move on
    joints: np.ndarray | None = None  # if set: a joint-space move to these arm joints (pos/rot unused)


class DampedLeastSquaresIK:
    """Joint positions putting a site at a pose (kinematics only, on a scratch MjData)."""

    def __init__(self, model: mujoco.MjModel, site: int, rotation_weight: float = 0.5, damping: float = 0.03):
        self.model = model
        self.data = mujoco.MjData(model)
        self.site = site
        self.rotation_weight = rotation_weight
        self.damping = damping
        self.forearm_bodies = [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in ("panda0_link4", "panda0_link5")
        ]
        self.forearm_min_z: float | None = None
        self.low = model.jnt_range[:7, 0] + 0.02
        self.high = model.jnt_range[:7, 1] - 0.02

    def solve(self, q_start: np.ndarray, pos: np.ndarray, rot: np.ndarray, iterations: int = 8) -> np.ndarray:
        m, d = self.model, self.data
        q = q_start.copy()
        jac_pos, jac_rot = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(iterations):
            d.qpos[:7] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, jac_pos, jac_rot, self.site)
            rows = [jac_pos[:, :7], self.rotation_weight * jac_rot[:, :7]]
            current = d.site_xmat[self.site].reshape(3, 3)
            errors = [pos - d.site_xpos[self.site], self.rotation_weight * rotation_vector(rot @ current.T)]
            # keep the forearm above the counter the robot stands on (an extra task row,
            # active only when the forearm is too low; used for the low kettle reach)
            for body in self.forearm_bodies if self.forearm_min_z is not None else ():
                if d.xpos[body, 2] < self.forearm_min_z:
                    jac_body = np.zeros((3, m.nv))
                    mujoco.mj_jacBody(m, d, jac_body, None, body)
                    rows.append(jac_body[2:3, :7])
                    errors.append(np.array([self.forearm_min_z - d.xpos[body, 2]]))
            jac, error = np.vstack(rows), np.concatenate(errors)
            pinv = jac.T @ np.linalg.inv(jac @ jac.T + self.damping**2 * np.eye(len(error)))
            null = np.eye(7) - pinv @ jac
            q = np.clip(q + pinv @ error + null @ (0.05 * (NOMINAL_POSTURE - q)), self.low, self.high)
        return q


class KitchenExpert:
    """`order`: the sub-tasks to do, in this order (default: all 4, shuffled per episode)."""

    def __init__(self, env, rng: np.random.Generator, action_noise: float = 0.03, order: list[str] | None = None):
        unknown = [t for t in (order or []) if t not in TASKS]
        if unknown:
            raise ValueError(f"kitchen expert tasks must be among {TASKS}, got {unknown}")
        self.env = env
        self.rng = rng
        self.action_noise = action_noise
        self.fixed_order = list(order) if order else None
        model = env.model
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        self.sites = {
            name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
            for name in ("microhandle_site", "kettle_site", "light_site", "slide_site")
        }
        self.microwave_qpos = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "microwave")]
        self.kettle_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "kettle")
        self.ik = DampedLeastSquaresIK(model, self.site)
        self._scratch = mujoco.MjData(model)

    # -- episode state ----------------------------------------------------------
    def reset(self) -> None:
        self.order = self.fixed_order or [TASKS[i] for i in self.rng.permutation(len(TASKS))]
        self.speed_scale = self.rng.uniform(0.85, 1.15)
        self.task_index = -1
        self.waypoints: list[Waypoint] = []
        self.home_joints = self.env.data.qpos[:7].copy()
        self.carrot_pos = self.env.data.site_xpos[self.site].copy()
        self.carrot_rot = self.env.data.site_xmat[self.site].reshape(3, 3).copy()
        self.integral = np.zeros(7)
        self.hold_left = None
        self.waited = 0
        self.pending_planner = None
        self.joint_carrot = None
        self._next_task()

    def _next_task(self) -> None:
        self.task_index += 1
        if self.task_index < len(self.order):
            planner = {
                "microwave": self._plan_microwave,
                "kettle": self._plan_kettle,
                "light switch": self._plan_light,
                "slide cabinet": self._plan_slide,
            }[self.order[self.task_index]]
            # transit in joint space to the start posture (every sub-task plan starts from
            # there), then plan the task itself from the state at that moment
            if self.task_index == 0:
                self.waypoints, self.pending_planner = planner(), None
                return
            home = self.home_joints + self.rng.uniform(-0.05, 0.05, size=7)
            self.waypoints = [Waypoint(None, None, self._current_gripper(), joints=home, tolerance=0.1, patience=10)]
            self.pending_planner = planner
        else:  # all done: back to the start posture and wait
            self.waypoints = [Waypoint(None, None, OPEN, joints=self.home_joints, hold=10_000)]
        self.hold_left = None

    def _current_gripper(self) -> float:
        return self.waypoints[-1].gripper if self.waypoints else OPEN

    def _jitter(self, scale: float = 0.01) -> np.ndarray:
        return self.rng.uniform(-scale, scale, size=3)

    def _site(self, name: str) -> np.ndarray:
        return self.env.data.site_xpos[self.sites[name]].copy()

    # -- sub-task plans (waypoint lists, from the current privileged state) -----
    def _plan_microwave(self) -> list[Waypoint]:
        self.ik.forearm_min_z = None
        pitch = np.deg2rad(self.rng.uniform(-55, -45))
        rot0 = rotation_x(pitch) @ FORWARD
        approach = rot0[:, 2]
        handle = self._site("microhandle_site") + self._jitter(0.005)
        grasp = handle + 0.01 * approach
        path = [
            Waypoint(handle - 0.1 * approach, rot0, OPEN, tolerance=0.015, patience=15),
            Waypoint(grasp, rot0, OPEN, speed=0.02, tolerance=0.015, patience=4),
            Waypoint(grasp, rot0, CLOSED, hold=4),
        ]
        # follow the handle's arc as the door opens; the hand turns with the door
        for angle in np.linspace(-0.15, -self.rng.uniform(0.8, 0.9), 6):
            arc = self._handle_on_arc(angle) + (grasp - handle)
            path.append(Waypoint(arc, rotation_z(angle) @ rot0, CLOSED, speed=0.012, tolerance=0.03))
        last = path[-1]
        path.append(Waypoint(last.pos, last.rot, OPEN, hold=3))
        path.append(Waypoint(last.pos - 0.1 * (last.rot[:, 2]), last.rot, OPEN, tolerance=0.04))
        return path

    def _handle_on_arc(self, door_angle: float) -> np.ndarray:
        d = self._scratch
        d.qpos[:] = self.env.data.qpos
        d.qpos[self.microwave_qpos] = door_angle
        mujoco.mj_kinematics(self.env.model, d)
        return d.site_xpos[self.sites["microhandle_site"]].copy()

    def _plan_kettle(self) -> list[Waypoint]:
        # hook and carry: the handle is an arch (a bar along x on two posts); slide the
        # closed fingers through it under the bar, lift so the bar hangs on them, carry
        # the kettle to the goal burner, set it down and pull out backwards
        rot = FORWARD
        self.ik.forearm_min_z = FOREARM_MIN_Z
        handle = self._site("kettle_site") + self._jitter(0.004)
        under = handle + [0.0, self.rng.uniform(0.0, 0.015), -0.06]
        lift = np.array([0.0, 0.0, self.rng.uniform(0.04, 0.05)])
        # the hanging kettle swings ahead of the hand: stop a little short of the goal
        shift = KETTLE_GOAL - self.env.data.xpos[self.kettle_body] + [0.0, -0.03, 0.0]
        shift[2] = 0.0
        return [
            Waypoint(under + [0.0, -0.12, 0.0], rot, CLOSED, tolerance=0.015, patience=15),
            Waypoint(under, rot, CLOSED, speed=0.015, tolerance=0.015, patience=6),
            Waypoint(under + lift, rot, CLOSED, speed=0.01, tolerance=0.015),
            Waypoint(under + lift + shift, rot, CLOSED, speed=0.015, tolerance=0.02),
            Waypoint(under + shift + [0.0, 0.0, 0.01], rot, CLOSED, speed=0.01, tolerance=0.015, patience=6),
            Waypoint(under + shift + [0.0, -0.12, -0.02], rot, CLOSED, speed=0.015, tolerance=0.03),
        ]

    def _plan_light(self) -> list[Waypoint]:
        self.ik.forearm_min_z = None
        switch = self._site("light_site") + self._jitter(0.005)
        rot = FORWARD
        start = switch + [0.07, 0.0, 0.0]
        return [
            Waypoint(start + [0.0, -0.12, 0.0], rot, CLOSED, tolerance=0.02, patience=10),
            Waypoint(start, rot, CLOSED, speed=0.02, tolerance=0.015, patience=4),
            Waypoint(switch + [-self.rng.uniform(0.08, 0.1), 0.0, 0.0], rot, CLOSED, speed=0.012, tolerance=0.02),
            Waypoint(switch + [-0.08, -0.12, 0.0], rot, CLOSED, tolerance=0.04),
        ]

    def _plan_slide(self) -> list[Waypoint]:
        self.ik.forearm_min_z = None
        handle = self._site("slide_site") + self._jitter(0.005)
        rot = FORWARD
        start = handle + [-0.07, 0.0, 0.0]
        return [
            Waypoint(start + [0.0, -0.12, 0.0], rot, CLOSED, tolerance=0.02, patience=10),
            Waypoint(start, rot, CLOSED, speed=0.02, tolerance=0.015, patience=4),
            Waypoint(handle + [self.rng.uniform(0.2, 0.25), 0.0, 0.0], rot, CLOSED, speed=0.015, tolerance=0.02),
            Waypoint(handle + [0.2, -0.12, 0.0], rot, CLOSED, tolerance=0.04),
        ]

    # -- control ------------------------------------------------------------------
    def _advance_carrot(self, waypoint: Waypoint) -> None:
        step = waypoint.speed * self.speed_scale
        delta = waypoint.pos - self.carrot_pos
        distance = np.linalg.norm(delta)
        self.carrot_pos = waypoint.pos.copy() if distance <= step else self.carrot_pos + delta * (step / distance)
        turn = rotation_vector(waypoint.rot @ self.carrot_rot.T)
        angle = np.linalg.norm(turn)
        max_turn = 0.08
        if angle > max_turn:
            turn = turn * (max_turn / angle)
        self.carrot_rot = rotation_from_vector(turn) @ self.carrot_rot

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        data = self.env.data
        waypoint = self.waypoints[0]
        q = data.qpos[:7].copy()
        if waypoint.joints is not None:
            # joint-space carrot: at most JOINT_STEP rad per step towards the posture
            if self.joint_carrot is None:
                self.joint_carrot = q.copy()
            delta = waypoint.joints - self.joint_carrot
            self.joint_carrot = self.joint_carrot + delta * min(1.0, JOINT_STEP / max(np.abs(delta).max(), 1e-9))
            q_target = self.joint_carrot
            carrot_there = np.allclose(self.joint_carrot, waypoint.joints)
            close = np.abs(q - waypoint.joints).max() < waypoint.tolerance
        else:
            self._advance_carrot(waypoint)
            ee = data.site_xpos[self.site]
            carrot_there = np.allclose(self.carrot_pos, waypoint.pos)
            close = np.linalg.norm(ee - waypoint.pos) < waypoint.tolerance
            q_target = self.ik.solve(q, self.carrot_pos, self.carrot_rot)
        self.waited = self.waited + 1 if carrot_there else 0
        reached = carrot_there and (close or self.waited > waypoint.patience)
        if reached or self.hold_left is not None:
            self.hold_left = waypoint.hold if self.hold_left is None else self.hold_left - 1
            if self.hold_left <= 0:
                self.waypoints.pop(0)
                self.hold_left = None
                self.waited = 0
                if waypoint.joints is not None:  # Cartesian carrot restarts at the hand
                    self.joint_carrot = None
                    self.carrot_pos = data.site_xpos[self.site].copy()
                    self.carrot_rot = data.site_xmat[self.site].reshape(3, 3).copy()
                if not self.waypoints and self.pending_planner is not None:
                    # plan from the state at the start of the task, after the transit
                    self.waypoints, self.pending_planner = self.pending_planner(), None
                elif not self.waypoints:
                    self._next_task()
        error = q_target - q
        # integrate only near the target (no wind-up while the joints are still moving)
        self.integral = np.clip(self.integral + np.where(np.abs(error) < 0.2, error, 0.0), -1.0, 1.0)
        velocity = (1.0 * error + 0.2 * self.integral) / DT
        action = np.zeros(9)
        action[:7] = np.clip(velocity / VELOCITY_SCALE + self.rng.normal(0.0, self.action_noise, 7), -1.0, 1.0)
        action[7:] = waypoint.gripper
        return action
