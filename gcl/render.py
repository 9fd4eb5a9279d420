"""Offscreen camera frames with ``mujoco.Renderer`` (OSMesa), tuned for speed.

Rendering is the slow stage on CPU (docs/design.md §4): the cost is multisampling, shadows and triangle
count, not image size. ``fast=True`` turns off MSAA (``offsamples = 0``), shadows
(``shadowsize = 0``), reflections and the skybox and sizes the offscreen buffer to the frame;
``hide_groups`` hides geom groups (robosuite's collision geoms, group 0, when the visual meshes
are drawn). ``fast=False`` renders with the model's own visual settings. The settings live in
each renderer's OpenGL context: a renderer sets them on the model while it builds its context
and puts the model's own values back, so renderers of one model never change each other's
look. Frames come back right side up (row 0 = top of the image), uint8 (H, W, 3).
"""

from __future__ import annotations

import atexit
import weakref

import mujoco
import numpy as np

from gcl.errors import UserError

_LIVE: "weakref.WeakSet[CameraRenderer]" = weakref.WeakSet()


def _close_all() -> None:
    for r in list(_LIVE):
        r.close()


atexit.register(_close_all)


def apply_fast_settings(model: mujoco.MjModel, height: int, width: int) -> None:
    """Set the model's visual quality to the fast settings for frames of (height, width)."""
    model.vis.quality.offsamples = 0
    model.vis.quality.shadowsize = 0
    model.vis.global_.offwidth = max(int(width), 1)
    model.vis.global_.offheight = max(int(height), 1)


class CameraRenderer:
    """Renders named cameras of one (model, data) pair; one ``mujoco.Renderer`` per frame size.

    ``hide_groups`` are geom groups not drawn (e.g. robosuite's collision geoms, group 0).
    Call :meth:`close` when done (also done at interpreter exit) — OSMesa contexts left to the
    garbage collector print "Exception ignored in Renderer.__del__".
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, fast: bool = True,
                 hide_groups: tuple[int, ...] = ()):
        self.model = model
        self.data = data
        self.fast = fast
        self.option = mujoco.MjvOption()
        for g in hide_groups:
            self.option.geomgroup[g] = 0
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        _LIVE.add(self)

    def _renderer(self, height: int, width: int) -> mujoco.Renderer:
        key = (height, width)
        if key not in self._renderers:
            quality, buffer = self.model.vis.quality, self.model.vis.global_
            saved = (quality.offsamples, quality.shadowsize, buffer.offwidth, buffer.offheight)
            try:
                if self.fast:
                    apply_fast_settings(self.model, height, width)
                else:
                    buffer.offwidth = max(buffer.offwidth, width)
                    buffer.offheight = max(buffer.offheight, height)
                # the context reads these once, when it is made
                self._renderers[key] = mujoco.Renderer(self.model, height, width)
            finally:
                quality.offsamples, quality.shadowsize, buffer.offwidth, buffer.offheight = saved
        return self._renderers[key]

    def render(self, camera: str, height: int, width: int) -> np.ndarray:
        """One RGB frame from ``camera`` at (height, width), uint8, right side up."""
        if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise UserError(f"render: camera: {camera!r} is not in the model")
        r = self._renderer(int(height), int(width))
        r.update_scene(self.data, camera=camera, scene_option=self.option)
        if self.fast:
            flags = r.scene.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        return r.render().copy()

    def close(self) -> None:
        """Free the OSMesa contexts."""
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
        _LIVE.discard(self)
