"""One ADL scene: random layout -> MJCF -> MuJoCo model with the parts as sites.

World frame (metres), also the robot frame of the stored trajectories: origin at the
centre of the table top surface, x to the right as seen from the robot, y away from the
robot, z up. The robot stands at the near edge (y = -0.5) and the camera looks over its
shoulder toward the table; the manikin sits at the far edge or at a side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from affordflow.sim.adl import camera, render  # noqa: F401  (render sets MUJOCO_GL before mujoco is imported)
from affordflow.sim.adl.manikin import ELBOW, WRIST, ManikinModel, build_manikin
from affordflow.sim.adl.objects import OBJECT_KINDS, Geom, ObjectModel
from affordflow.sim.adl.tasks import REQUIRED_OBJECTS, TASK_PARTS, part_name

import mujoco  # noqa: E402  (after render sets MUJOCO_GL)

TABLE_HALF = (0.75, 0.5)  # the table top is 1.5 m x 1 m
TABLE_HEIGHT = 0.75
SEAT_OFFSET = 0.15  # manikin torso origin behind the table edge
CAMERA = "view"


@dataclass
class Placed:
    kind: str
    model: ObjectModel
    x: float
    y: float
    yaw: float  # radians


@dataclass
class Layout:
    objects: list[Placed]
    manikin: ManikinModel
    manikin_xy: np.ndarray
    manikin_yaw: float
    head_yaw: float  # relative to the torso
    eye: np.ndarray
    target: np.ndarray
    fovy: float
    table_rgba: tuple


def _rot2(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point in p (n, 2) to the segment a-b."""
    t = np.clip((p - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)


def sample_layout(rng: np.random.Generator) -> Layout | None:
    """A random layout, or None when the objects did not fit (the caller retries)."""
    hx, hy = TABLE_HALF
    eye = np.array([0.0, -1.65, 1.3]) + rng.uniform(-0.05, 0.05, 3)
    target = np.array([0.0, 0.15, 0.14]) + rng.uniform(-0.04, 0.04, 3)
    fovy = float(rng.uniform(56.0, 60.0))

    side = rng.choice(["far", "far", "left", "right"])
    if side == "far":
        xy, yaw = np.array([rng.uniform(-0.4, 0.4), hy + SEAT_OFFSET]), -np.pi / 2
    elif side == "left":
        xy, yaw = np.array([-hx - SEAT_OFFSET, rng.uniform(0.25, 0.4)]), 0.0
    else:
        xy, yaw = np.array([hx + SEAT_OFFSET, rng.uniform(0.25, 0.4)]), np.pi
    yaw += rng.uniform(-0.15, 0.15)
    # the head turns toward the robot (camera), as a person attending to it would
    to_eye = eye[:2] - xy
    head_yaw = np.arctan2(to_eye[1], to_eye[0]) - yaw
    head_yaw = float(np.clip((head_yaw + np.pi) % (2 * np.pi) - np.pi, -1.1, 1.1) + rng.uniform(-0.15, 0.15))
    manikin = build_manikin(rng)
    footprint = [(xy + _rot2(yaw) @ a, xy + _rot2(yaw) @ b, r) for a, b, r in manikin.table_footprint]

    distractors = sorted(set(OBJECT_KINDS) - set(REQUIRED_OBJECTS))
    n_extra = int(rng.integers(1, 5))
    kinds = list(REQUIRED_OBJECTS) + list(rng.choice(distractors, n_extra, replace=False))
    models = [OBJECT_KINDS[k](rng) for k in kinds]
    order = np.argsort([-m.radius for m in models])  # big ones first: they are hardest to fit
    placed: list[Placed] = []
    margin = 0.03
    for i in order:
        m = models[i]
        # many candidate positions at once; keep the first that overlaps nothing placed so far
        lo, hi = np.array([-hx, -hy]) + m.radius + margin, np.array([hx, hy]) - m.radius - margin
        cand = rng.uniform(lo, hi, size=(1000, 2))
        free = np.ones(len(cand), dtype=bool)
        for o in placed:
            free &= np.hypot(cand[:, 0] - o.x, cand[:, 1] - o.y) > m.radius + o.model.radius
        for a, b, r in footprint:
            free &= _segment_distance(cand, a, b) > m.radius + r
        if not free.any():
            return None
        x, y = cand[np.argmax(free)]
        placed.append(Placed(kinds[i], m, float(x), float(y), float(rng.uniform(-np.pi, np.pi))))
    wood = np.clip(np.array([0.62, 0.45, 0.3]) + rng.uniform(-0.1, 0.1, 3), 0, 1)
    return Layout(placed, manikin, xy, float(yaw), head_yaw, eye, target, fovy, (*wood, 1.0))


def _fmt(values) -> str:
    return " ".join(f"{float(v):.5g}" for v in values)


def _geom_xml(g: Geom) -> str:
    where = f'fromto="{_fmt(g.fromto)}"' if g.fromto is not None else f'pos="{_fmt(g.pos)}" euler="{_fmt(g.euler)}"'
    return f'<geom type="{g.type}" size="{_fmt(g.size)}" {where} rgba="{_fmt(g.rgba)}"/>'


def _site_xml(name: str, pos) -> str:
    # group 5 is not drawn by the default render options: sites stay invisible
    return f'<site name="{name}" pos="{_fmt(pos)}" size="0.004" group="5"/>'


def layout_to_mjcf(layout: Layout, image_size: int) -> str:
    hx, hy = TABLE_HALF
    bodies = []
    for o in layout.objects:
        inner = [_geom_xml(g) for g in o.model.geoms]
        inner += [_site_xml(part_name(o.kind, s), p) for s, p in o.model.sites.items()]
        bodies.append(
            f'<body name="{o.kind}" pos="{o.x:.5g} {o.y:.5g} 0" euler="0 0 {np.degrees(o.yaw):.5g}">{"".join(inner)}</body>'
        )
    m = layout.manikin
    head = [_geom_xml(g) for g in m.head_geoms] + [_site_xml(part_name("manikin", s), p) for s, p in m.head_sites.items()]
    torso = [_geom_xml(g) for g in m.torso_geoms] + [_site_xml(part_name("manikin", s), p) for s, p in m.torso_sites.items()]
    bodies.append(
        f'<body name="manikin" pos="{_fmt(layout.manikin_xy)} 0" euler="0 0 {np.degrees(layout.manikin_yaw):.5g}">'
        f'{"".join(torso)}<body name="head" pos="{_fmt(m.head_pos)}" euler="0 0 {np.degrees(layout.head_yaw):.5g}">'
        f'{"".join(head)}</body></body>'
    )
    legs = "".join(
        f'<geom type="box" size="0.03 0.03 {TABLE_HEIGHT / 2 - 0.02:.4g}" pos="{sx * (hx - 0.06):.4g} {sy * (hy - 0.06):.4g} '
        f'{-TABLE_HEIGHT / 2 - 0.02:.4g}" rgba="{_fmt(layout.table_rgba)}"/>'
        for sx in (-1, 1)
        for sy in (-1, 1)
    )
    xyaxes = camera.look_at_xyaxes(layout.eye, layout.target)
    return f"""<mujoco model="adl_scene">
  <compiler angle="degree"/>
  <statistic extent="2" center="0 0 0"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="{image_size}" offheight="{image_size}"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  </visual>
  <default><geom contype="0" conaffinity="0"/></default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.85 0.88 0.92" rgb2="0.55 0.6 0.7" width="64" height="64"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.55 0.55 0.52" rgb2="0.45 0.45 0.43" width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0.2 0.3 -1" diffuse="0.35 0.35 0.35" castshadow="false"/>
    <geom type="plane" size="4 4 0.1" pos="0 0 {-TABLE_HEIGHT}" material="floor"/>
    <geom type="box" size="{hx} {hy} 0.02" pos="0 0 -0.02" rgba="{_fmt(layout.table_rgba)}"/>
    {legs}
    <camera name="{CAMERA}" pos="{_fmt(layout.eye)}" xyaxes="{_fmt(xyaxes)}" fovy="{layout.fovy:.5g}"/>
    {"".join(bodies)}
  </worldbody>
</mujoco>"""


@dataclass
class CompiledScene:
    model: mujoco.MjModel
    data: mujoco.MjData
    parts: dict[str, np.ndarray]  # "owner/site" -> world xyz
    K: np.ndarray
    world_to_camera: np.ndarray
    face_dir: np.ndarray  # unit vector the manikin's face points to (world)
    forearm_axis: np.ndarray  # unit vector elbow -> wrist of the right forearm (world)


def compile_scene(layout: Layout, image_size: int) -> CompiledScene:
    model = mujoco.MjModel.from_xml_string(layout_to_mjcf(layout, image_size))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    parts = {}
    for task_parts in TASK_PARTS.values():
        for owner, site in task_parts:
            name = part_name(owner, site)
            parts[name] = data.site(name).xpos.copy()
    cam = data.camera(CAMERA)
    yaw = layout.manikin_yaw + layout.head_yaw
    r = _rot2(layout.manikin_yaw)
    axis = r @ (WRIST[:2] - ELBOW[:2])
    return CompiledScene(
        model,
        data,
        parts,
        camera.intrinsics(layout.fovy, image_size, image_size),
        camera.extrinsics(cam.xpos, cam.xmat),
        np.array([np.cos(yaw), np.sin(yaw), 0.0]),
        np.array([*axis / np.linalg.norm(axis), 0.0]),
    )


def pixel_ray_depth(scene: CompiledScene, eye: np.ndarray, u: float, v: float) -> float:
    """Camera-frame z of the first surface on the ray through the centre of pixel (u, v).

    This is what the depth render holds at that pixel, found by ray casting instead of
    rendering, so invalid layouts are rejected before the (slower) render.
    """
    ray_cam = np.linalg.inv(scene.K) @ np.array([np.floor(u) + 0.5, np.floor(v) + 0.5, 1.0])
    ray_cam /= np.linalg.norm(ray_cam)
    ray_world = scene.world_to_camera[:3, :3].T @ ray_cam
    geomid = np.zeros(1, dtype=np.int32)
    hit = mujoco.mj_ray(scene.model, scene.data, eye, ray_world, None, 1, -1, geomid)
    return float(hit * ray_cam[2]) if hit >= 0 else float("inf")
