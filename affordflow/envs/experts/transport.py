"""Scripted TwoArmTransport expert: both arms from privileged object poses.

Arm 0 (start side) takes the lid off the start bin and puts it on the table, picks the
hammer (payload) by its handle, on its own side of the middle, and holds it up over the middle of the
table; arm 1 (target side) meanwhile moves the trash cube from the target bin into the
trash bin, then takes the hammer by the other end of its handle, arm 0 lets go, and
arm 1 drops the hammer into the target bin.

Each arm runs a generator that yields its (position, rotation, gripper) target once
per step; the two meet through `self.events` (the handover). Hands point down; the
fingers are turned to close across whatever they grasp. Per-episode variation: waypoint
offsets, lift heights, the handover point, speeds and action noise drawn from `rng`.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

from affordflow.envs.experts.osc import eef_pose, osc_action, rotation_z, wrap, yaw_of

OPEN, CLOSED = -1.0, 1.0
RIM_CLEARANCE_Z = 1.0  # bins are 0.15 m tall on 0.8 m tables: move sideways only above this
Target = tuple[np.ndarray, np.ndarray, float]


class TransportExpert:
    def __init__(self, env, rng: np.random.Generator, action_noise: float = 0.05):
        self.env = env
        self.rng = rng
        self.action_noise = action_noise

    def reset(self) -> None:
        sim = self.env.sim_env
        self.start_rot = [eef_pose(sim, arm)[1] for arm in (0, 1)]
        self.events: set[str] = set()
        self.speed = self.rng.uniform(0.7, 1.0)
        self.handover = np.array([self.rng.uniform(-0.05, 0.05), self.rng.uniform(-0.03, 0.03), self.rng.uniform(1.05, 1.12)])
        self.scripts = [self._arm0(), self._arm1()]
        self.last: list[Target | None] = [None, None]

    # -- helpers ---------------------------------------------------------------
    @property
    def transport(self):
        return self.env.sim_env.transport

    def _down(self, arm: int, finger_direction: np.ndarray) -> np.ndarray:
        """Hand pointing down, fingers closing along `finger_direction` (either sign)."""
        start = self.start_rot[arm]
        # robosuite's Panda fingers open and close along the end-effector site's x axis
        yaw = wrap(np.arctan2(finger_direction[1], finger_direction[0]) - yaw_of(start, axis=0), np.pi)
        return rotation_z(yaw) @ start

    def _hammer_axis(self) -> np.ndarray:
        """Unit vector along the handle (xy plane), pointing to arm 0's side (-y): arm 0
        holds the handle on its side of the middle, arm 1 takes it on the other side."""
        sim = self.env.sim_env
        model, data = sim.sim.model, sim.sim.data
        head = data.geom_xpos[model.geom_name2id("payload_head")]
        axis = head - data.body_xpos[self.transport.payload_body_id]
        axis[2] = 0.0
        axis /= np.linalg.norm(axis)
        return axis if axis[1] <= 0 else -axis

    def _move(self, arm: int, target, rot, gripper: float, tolerance: float = 0.012, max_steps: int = 80) -> Iterator[Target]:
        """Yield targets until the hand is within `tolerance` (or `max_steps` passed).
        `target` may be a callable: re-evaluated every step (a moving object)."""
        for _ in range(max_steps):
            goal = np.asarray(target() if callable(target) else target, dtype=np.float64)
            if np.linalg.norm(eef_pose(self.env.sim_env, arm)[0] - goal) < tolerance:
                return
            yield goal, rot, gripper

    def _hold(self, arm: int, steps: int, gripper: float) -> Iterator[Target]:
        pos, _ = eef_pose(self.env.sim_env, arm)
        rot = self.last[arm][1] if self.last[arm] is not None else self.start_rot[arm]
        for _ in range(steps):
            yield pos, rot, gripper

    def _wait_for(self, arm: int, event: str, gripper: float) -> Iterator[Target]:
        pos, _ = eef_pose(self.env.sim_env, arm)
        rot = self.last[arm][1] if self.last[arm] is not None else self.start_rot[arm]
        while event not in self.events:
            yield pos, rot, gripper

    def _pick(self, arm: int, point, finger_direction: np.ndarray, hover: float, depth: float = 0.0) -> Iterator[Target]:
        """Hover above `point` (and above the bin rims), descend vertically, close the fingers."""
        rot = self._down(arm, finger_direction)

        def above() -> np.ndarray:
            target = np.asarray(point() if callable(point) else point) + [0.0, 0.0, hover]
            target[2] = max(target[2], RIM_CLEARANCE_Z)
            return target

        at = lambda: np.asarray(point() if callable(point) else point) + [0.0, 0.0, depth]  # noqa: E731
        yield from self._move(arm, above, rot, OPEN, tolerance=0.02)
        yield from self._move(arm, at, rot, OPEN, tolerance=0.01, max_steps=60)
        yield from self._hold(arm, int(self.rng.integers(8, 12)), CLOSED)

    # -- the two arms' scripts ----------------------------------------------------
    def _arm0(self) -> Iterator[Target]:
        tr = self.transport
        # 1. lid: its handle is a bar along y, so close the fingers along x
        handle = tr.lid_handle_pos.copy()
        yield from self._pick(0, handle, np.array([1.0, 0.0, 0.0]), hover=self.rng.uniform(0.06, 0.1))
        rot = self.last[0][1]
        yield from self._move(0, handle + [0.0, 0.0, 0.15], rot, CLOSED, tolerance=0.03)
        aside = np.array([-0.2 + self.rng.uniform(-0.03, 0.03), -0.45, 1.05])
        yield from self._move(0, aside, rot, CLOSED, tolerance=0.03)
        yield from self._hold(0, 8, OPEN)
        # 2. hammer: grasp the handle on this arm's side of its middle, fingers across it
        axis = self._hammer_axis()
        across = np.array([-axis[1], axis[0], 0.0])
        grip = lambda: tr.payload_pos + 0.05 * self._hammer_axis()  # noqa: E731
        yield from self._move(0, grip() + [0.0, 0.0, 0.15], self._down(0, across), OPEN, tolerance=0.03)
        yield from self._pick(0, grip, across, hover=0.08, depth=self.rng.uniform(-0.005, 0.005))
        rot = self.last[0][1]
        yield from self._move(0, grip() + [0.0, 0.0, 0.2], rot, CLOSED, tolerance=0.03)
        # carry so that the middle of the handle ends at the handover point
        offset = grip() - tr.payload_pos
        yield from self._move(0, self.handover + offset, rot, CLOSED, tolerance=0.015, max_steps=100)
        self.events.add("hammer at handover")
        yield from self._wait_for(0, "arm 1 holds hammer", CLOSED)
        yield from self._hold(0, 8, OPEN)
        pos, _ = eef_pose(self.env.sim_env, 0)
        yield from self._move(0, pos + [0.0, -0.05, 0.08], rot, OPEN, tolerance=0.03, max_steps=25)
        self.events.add("arm 0 released")

    def _arm1(self) -> Iterator[Target]:
        tr = self.transport
        # 1. trash cube: turn the fingers to the nearest face
        cube_yaw = yaw_of(_quat_to_mat(tr.trash_quat))
        faces = np.array([np.cos(cube_yaw), np.sin(cube_yaw), 0.0])
        yield from self._pick(1, tr.trash_pos.copy(), faces, hover=self.rng.uniform(0.06, 0.1))
        rot = self.last[1][1]
        yield from self._move(1, tr.trash_pos + [0.0, 0.0, 0.2], rot, CLOSED, tolerance=0.03)
        over_bin = tr.trash_bin_pos + [self.rng.uniform(-0.03, 0.03), self.rng.uniform(-0.03, 0.03), 0.22]
        yield from self._move(1, over_bin, rot, CLOSED, tolerance=0.03)
        yield from self._hold(1, 8, OPEN)
        # 2. wait near the handover point, then take the far end of the handle
        yield from self._move(1, self.handover + [0.0, 0.15, 0.1], rot, OPEN, tolerance=0.04)
        yield from self._wait_for(1, "hammer at handover", OPEN)
        axis = self._hammer_axis()
        across = np.array([-axis[1], axis[0], 0.0])
        grip = lambda: tr.payload_pos - 0.06 * self._hammer_axis()  # noqa: E731
        yield from self._pick(1, grip, across, hover=0.08)
        self.events.add("arm 1 holds hammer")
        yield from self._wait_for(1, "arm 0 released", CLOSED)
        rot = self.last[1][1]
        pos, _ = eef_pose(self.env.sim_env, 1)
        yield from self._move(1, pos + [0.0, 0.0, 0.05], rot, CLOSED, tolerance=0.03)
        # the hammer's middle, not the hand, goes over the middle of the bin
        hand_offset = pos - tr.payload_pos
        hand_offset[2] = 0.0
        drop = tr.target_bin_pos + hand_offset + [*self.rng.uniform(-0.02, 0.02, size=2), 0.2]
        yield from self._move(1, drop, rot, CLOSED, tolerance=0.02, max_steps=120)
        yield from self._hold(1, 10, OPEN)
        yield from self._move(1, drop + [0.0, 0.1, 0.1], rot, OPEN, tolerance=0.03)

    # -- control ------------------------------------------------------------------
    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        sim = self.env.sim_env
        actions = []
        for arm in (0, 1):
            target = next(self.scripts[arm], None)
            if target is None:  # script finished: hold still, gripper as it was
                pos, _ = eef_pose(sim, arm)
                target = (pos, self.last[arm][1], self.last[arm][2])
            self.last[arm] = target
            pos, rot, gripper = target
            action = osc_action(sim, arm, pos, rot, gripper, max_speed=self.speed)
            action[:6] += self.rng.normal(0.0, self.action_noise, size=6)
            actions.append(np.clip(action, -1.0, 1.0))
        return np.concatenate(actions)


def _quat_to_mat(quat_xyzw: np.ndarray) -> np.ndarray:
    from robosuite.utils import transform_utils as T

    return T.quat2mat(np.asarray(quat_xyzw, dtype=np.float64))
