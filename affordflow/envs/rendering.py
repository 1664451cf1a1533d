"""Cheap offscreen frames of a MuJoCo scene for rollout videos.

Multisampling, shadows and reflections are off (software EGL/OSMesa renders them
slowly and low-resolution videos do not need them). Renderers still open when the
interpreter exits are closed first: freeing an EGL context after the EGL library has
been unloaded prints tracebacks.
"""

from __future__ import annotations

import atexit
import os
import weakref

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is first imported

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

_OPEN: "weakref.WeakSet[FrameRenderer]" = weakref.WeakSet()
_exit_hook_registered = False


class FrameRenderer:
    def __init__(self, model: mujoco.MjModel, size: int):
        global _exit_hook_registered
        model.vis.quality.offsamples = 0
        self._renderer = mujoco.Renderer(model, size, size)
        _OPEN.add(self)
        if not _exit_hook_registered:
            # registered after every library that terminates EGL at exit (mujoco.egl,
            # robosuite) was imported, so it runs before them (atexit is last-in first-out)
            atexit.register(_close_open_renderers)
            _exit_hook_registered = True

    def render(self, data: mujoco.MjData, camera: str | int | mujoco.MjvCamera) -> np.ndarray:
        self._renderer.update_scene(data, camera=camera)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        _OPEN.discard(self)


def _close_open_renderers() -> None:
    for renderer in list(_OPEN):
        renderer.close()
