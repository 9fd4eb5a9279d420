"""What the robosuite tasks share: a quiet lazy import, Panda controller configs, the arm state.

robosuite is imported only here, only when a robosuite task is built (its import is slow and
logs warnings about optional extras; below ERROR they are dropped). Images follow the OpenCV
convention (right side up); our own frames come from :class:`gcl.envs.render.CameraRenderer`.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import warnings
from functools import lru_cache
from types import ModuleType
from typing import Any, Iterator

import mujoco
import numpy as np

from gcl.envs.render import CameraRenderer


def _below_error(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.ERROR


@lru_cache(maxsize=1)
def import_robosuite() -> ModuleType:
    """``import robosuite`` with its console logging cut to errors and OpenCV image convention."""
    logging.getLogger("robosuite_logs").addFilter(_below_error)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import robosuite
        import robosuite.macros as macros
    macros.IMAGE_CONVENTION = "opencv"
    logging.getLogger("robosuite_logs").setLevel(logging.ERROR)
    return robosuite


def panda_controller_config(arm_type: str, **overrides: Any) -> dict:
    """The Panda's default composite controller with the arm part set to ``arm_type``.

    ``OSC_POSITION`` takes (dx, dy, dz) ∈ [−1, 1]³ scaled to ±5 cm per step; ``OSC_POSE`` adds
    (droll, dpitch, dyaw) scaled to ±0.5 rad; the gripper is one more action.
    """
    rs = import_robosuite()
    from robosuite.controllers import load_composite_controller_config

    cfg = copy.deepcopy(load_composite_controller_config(robot="Panda"))
    arm = cfg["body_parts"]["right"]
    arm["type"] = arm_type
    if arm_type == "OSC_POSITION":
        arm["output_max"], arm["output_min"] = [0.05] * 3, [-0.05] * 3
        arm.pop("orientation_limits", None)
        arm.pop("uncouple_pos_ori", None)
    arm.update(overrides)
    del rs
    return cfg


@contextlib.contextmanager
def isolated_global_rng(seed: int = 0) -> Iterator[None]:
    """Run robosuite code that draws from ``np.random`` (object sizes, placements) reproducibly
    with ``seed``, restoring the caller's global RNG state afterwards."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def make_env(name_or_class: Any, seed: int = 0, **kwargs: Any) -> Any:
    """``robosuite.make(name, **kwargs)`` (or ``cls(**kwargs)``) under :func:`isolated_global_rng`."""
    rs = import_robosuite()
    with isolated_global_rng(seed):
        if isinstance(name_or_class, str):
            return rs.make(name_or_class, **kwargs)
        return name_or_class(**kwargs)


class PandaSim:
    """A robosuite env with state read straight from MuJoCo and fast camera frames.

    ``eef_pos``/``eef_vel`` are the world position and linear velocity of the gripper's
    grip site (between the fingertips).
    """

    def __init__(self, env: Any):
        self.env = env
        self.model: mujoco.MjModel = env.sim.model._model
        self.data: mujoco.MjData = env.sim.data._data
        robot = env.robots[0]
        self.eef_site = int(robot.eef_site_id["right"])
        self._vel = np.zeros(6)

    def eef_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.eef_site].copy()

    def eef_vel(self) -> np.ndarray:
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self.eef_site, self._vel, 0)
        return self._vel[3:].copy()

    def renderer(self, fast: bool = True) -> CameraRenderer:
        """A camera renderer on this sim; robosuite's collision geoms (group 0) are hidden."""
        return CameraRenderer(self.model, self.data, fast=fast, hide_groups=(0,))

    def reset(self) -> None:
        """robosuite's reset, deterministic and leaving the global RNG as it was."""
        with isolated_global_rng(0):
            self.env.reset()

    def step(self, action: np.ndarray) -> None:
        """One control step (control_freq) through robosuite's controller."""
        self.env.step(action)
