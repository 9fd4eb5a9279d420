"""CameraRenderer: fast settings, right-side-up frames, bad camera names, renderers of one model
independent of each other."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from gcl.render import CameraRenderer
from gcl.errors import UserError

_XML = """
<mujoco>
  <visual><quality offsamples="4" shadowsize="4096"/></visual>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <camera name="front" pos="0 -2 0" xyaxes="1 0 0 0 0 1"/>
    <geom type="box" pos="0 0 0.5" size="0.3 0.1 0.3" rgba="1 0 0 1"/>
    <geom type="box" pos="0 0 -0.5" size="0.3 0.1 0.3" rgba="0 0 1 1" group="2"/>
  </worldbody>
</mujoco>
"""


def test_fast_frames_are_right_side_up_and_groups_can_be_hidden() -> None:
    model = mujoco.MjModel.from_xml_string(_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    r = CameraRenderer(model, data, fast=True)
    f = r.render("front", 32, 48)
    assert f.shape == (32, 48, 3) and f.dtype == np.uint8
    # the fast settings are the renderer's own: the model keeps its values
    assert model.vis.quality.offsamples == 4 and model.vis.quality.shadowsize == 4096
    assert (model.vis.global_.offheight, model.vis.global_.offwidth) == (480, 640)
    top, bottom = f[:16].astype(int), f[16:].astype(int)
    # the red box is above the camera axis, the blue one below: red at the top of the image
    assert (top[..., 0] - top[..., 2]).max() > 100 and (bottom[..., 2] - bottom[..., 0]).max() > 100
    r.close()
    hidden = CameraRenderer(model, data, fast=True, hide_groups=(2,))
    g = hidden.render("front", 32, 48).astype(int)
    assert (g[16:, :, 2] - g[16:, :, 0]).max() < 50  # the blue box (group 2) is not drawn
    with pytest.raises(UserError, match="camera"):
        hidden.render("side", 32, 48)
    hidden.close()


_TILTED = """
<mujoco>
  <visual><quality offsamples="8"/></visual>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <camera name="front" pos="0 -2 0" xyaxes="1 0 0 0 0 1"/>
    <geom type="box" pos="0 0 0" euler="0 30 0" size="0.4 0.1 0.4" rgba="1 1 1 1"/>
  </worldbody>
</mujoco>
"""


def _edge_shades(frame: np.ndarray) -> int:
    """How many distinct grey levels the frame has (MSAA blends a tilted edge into many)."""
    return len(np.unique(frame[..., 0]))


def test_a_full_renderer_after_a_fast_one_keeps_the_models_multisampling() -> None:
    model = mujoco.MjModel.from_xml_string(_TILTED)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    fast = CameraRenderer(model, data, fast=True)
    full = CameraRenderer(model, data, fast=False)
    try:
        a = fast.render("front", 64, 64)
        b = full.render("front", 256, 320)
        assert b.shape == (256, 320, 3)
        again = fast.render("front", 64, 64)
    finally:
        fast.close()
        full.close()
    np.testing.assert_array_equal(a, again)
    # the box face is flat-lit: without MSAA the frame has few grey levels; with it the tilted
    # edges add intermediate ones
    assert _edge_shades(b) > _edge_shades(a) + 10
