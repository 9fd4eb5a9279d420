"""What the robosuite tasks share: Panda controller configs, the arm state, the task on one shared
sim and its episode env.

robosuite is imported lazily (:func:`gcl.robosuite_compat.import_robosuite`, quiet below ERROR),
only when a robosuite task is built. Images follow the OpenCV convention (right side up); our own
frames come from :class:`gcl.render.CameraRenderer`.
"""

from __future__ import annotations

import abc
import contextlib
import copy
from typing import Any, Iterator

import mujoco
import numpy as np

from gcl.envs.base import Condition, Task
from gcl.errors import UserError
from gcl.render import CameraRenderer
from gcl.robosuite_compat import import_robosuite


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


TABLE_TOP = 0.8  # robosuite's table top (the table arena's offset), world z in metres

SIMPLE_COLOURS = {
    "robot": (0.65, 0.65, 0.7, 1.0),
    "gripper": (0.15, 0.15, 0.2, 1.0),
    "mount": (0.3, 0.3, 0.3, 1.0),
    "table": (0.92, 0.9, 0.85, 1.0),
}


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
        from gcl.envs.fast_osc import fast_step_for

        self._fast_step = fast_step_for(env)
        self.owner: object | None = None
        self._renderers: dict[tuple[bool, str], CameraRenderer] = {}

    @property
    def step_path(self) -> str:
        """``fast`` (:class:`gcl.envs.fast_osc.FastOSCStep`) or ``robosuite`` (its ``env.step``)."""
        return "robosuite" if self._fast_step is None else "fast"

    def claim(self, episode: object) -> None:
        """Mark ``episode`` as the one using this shared simulator (called by its reset)."""
        self.owner = episode

    def check_owner(self, episode: object, task: str) -> None:
        """Refuse to step an episode whose simulator another episode has reset since."""
        if self.owner is not episode:
            raise UserError(f"task {task}: episode: another episode of this task was reset since this one; "
                            "robosuite tasks share one simulator, run their episodes one at a time")

    def eef_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.eef_site].copy()

    def eef_vel(self) -> np.ndarray:
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self.eef_site, self._vel, 0)
        return self._vel[3:].copy()

    def renderer(self, fast: bool = True, style: str = "simple") -> CameraRenderer:
        """The camera renderer of this sim for (fast, style), made once and kept (making one
        uploads every mesh to a new OSMesa context: about a second for the Panda scene);
        :meth:`close` frees them.

        ``style="visual"`` draws robosuite's visual meshes (group 1; ~180k triangles for the Panda)
        and hides the collision geoms (group 0). ``style="simple"`` draws the collision geoms
        instead — boxes and coarse convex meshes, recoloured (robot grey, gripper dark, table
        light; objects keep their colour) — about 10x faster at 64x64 and still showing the
        gripper, the objects and the table the autoencoder needs. Group 2 (our markers) is drawn
        in both styles.
        """
        key = (bool(fast), style)
        if key not in self._renderers:
            if style == "visual":
                self._renderers[key] = CameraRenderer(self.model, self.data, fast=fast, hide_groups=(0,))
            elif style == "simple":
                self._recolour_collision_geoms()
                self._renderers[key] = CameraRenderer(self.model, self.data, fast=fast, hide_groups=(1,))
            else:
                raise UserError(f"render: style: {style!r} is not one of 'simple', 'visual'")
        return self._renderers[key]

    def video_frame(self, camera: str, height: int, width: int) -> np.ndarray:
        """A frame for people: robosuite's visual meshes under the fast settings (robosuite's
        lights cast no shadows, so only MSAA is left out), whatever style the policy's frames use."""
        return self.renderer(fast=True, style="visual").render(camera, height, width)

    def close(self) -> None:
        """Free the OSMesa contexts of this sim's renderers."""
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def _recolour_collision_geoms(self) -> None:
        """Give group-0 geoms plain colours for the simple drawing (rendering only; no physics)."""
        m = self.model
        for g in range(m.ngeom):
            if m.geom_group[g] != 0:
                continue
            body = m.body(m.geom_bodyid[g]).name
            if body.startswith("gripper0"):
                rgba = SIMPLE_COLOURS["gripper"]
            elif body.startswith("robot0"):
                rgba = SIMPLE_COLOURS["robot"]
            elif body.startswith("fixed_mount") or body.startswith("mount"):
                rgba = SIMPLE_COLOURS["mount"]
            elif body == "table":
                rgba = SIMPLE_COLOURS["table"]
            else:
                continue
            m.geom_rgba[g] = rgba

    def reset(self) -> None:
        """robosuite's reset, deterministic and leaving the global RNG as it was."""
        with isolated_global_rng(0):
            self.env.reset()

    def step(self, action: np.ndarray) -> None:
        """One control step (control_freq): robosuite's OSC and physics through
        :class:`gcl.envs.fast_osc.FastOSCStep` where it covers the env, else robosuite's ``env.step``."""
        if self._fast_step is not None:
            self._fast_step.step(action)
        else:
            self.env.step(action)


class RobosuiteTask(Task):
    """A task on one shared robosuite Panda env, built on first use; its episodes run one at a time."""

    # "simple": collision geoms drawn (far fewer triangles); "visual": robosuite's meshes. Set it
    # before any episode is made and keep it for demos and evaluation alike.
    render_style = "simple"

    def __init__(self) -> None:
        self._sim: PandaSim | None = None

    @abc.abstractmethod
    def robosuite_env(self) -> tuple[Any, str, dict[str, Any]]:
        """(environment name or class, OSC arm controller type, extra constructor arguments)."""

    def sim(self) -> PandaSim:
        """The one robosuite env of this task (built on first use, about a second); episodes share it."""
        if self._sim is None:
            self._sim = PandaSim(self.new_robosuite_env())
            self._sim.reset()
        return self._sim

    def new_robosuite_env(self) -> Any:
        """A new robosuite env with this task's arguments (no renderer, no camera observations)."""
        env_name, arm, extra = self.robosuite_env()
        return make_env(env_name, robots="Panda", controller_configs=panda_controller_config(arm),
                        initialization_noise=None, has_renderer=False, has_offscreen_renderer=False,
                        use_camera_obs=False, control_freq=int(round(1 / self.dt)), horizon=10_000,
                        ignore_done=True, hard_reset=False, **extra)

    def close(self) -> None:
        """Free the shared simulator's OSMesa renderers (also done at interpreter exit)."""
        if self._sim is not None:
            self._sim.close()


class RobosuiteEnv(abc.ABC):
    """One episode of a :class:`RobosuiteTask` on the task's shared sim.

    Every episode starts from robosuite's deterministic reset; a subclass then sets its condition
    in the scene (:meth:`_place`) and reads the state (:meth:`_state`).
    """

    def __init__(self, task: RobosuiteTask, condition: Condition, fast_render: bool = True):
        self.task = task
        self.condition = condition
        self.sim = task.sim()
        self._renderer: CameraRenderer | None = None
        self._fast = fast_render

    @abc.abstractmethod
    def _state(self) -> np.ndarray:
        """x_t, read straight from MuJoCo."""

    @abc.abstractmethod
    def _place(self) -> None:
        """Set the condition in the scene (object pose, target) after robosuite's reset."""

    def _controller_action(self, u: np.ndarray) -> np.ndarray:
        """The robosuite action for the clipped u (default: u itself, gripper command included)."""
        return u

    def reset(self) -> np.ndarray:
        self.sim.reset()
        self.sim.claim(self)
        self._place()
        return self._state()

    def step(self, u: np.ndarray) -> np.ndarray:
        self.sim.check_owner(self, self.task.name)
        self.sim.step(self._controller_action(self.task.check_action(u)))
        return self._state()

    def _check_camera(self, camera: str) -> None:
        """Refuse a camera the task lacks, or a frame of a sim another episode has reset since."""
        if camera not in self.task.cameras:
            raise UserError(f"task {self.task.name}: camera: {camera!r} not among {self.task.cameras}")
        self.sim.check_owner(self, self.task.name)

    def render(self, camera: str, height: int, width: int) -> np.ndarray:
        self._check_camera(camera)
        if self._renderer is None:
            self._renderer = self.sim.renderer(fast=self._fast, style=self.task.render_style)
        return self._renderer.render(camera, height, width)

    def render_video(self, camera: str, height: int, width: int) -> np.ndarray:
        """A frame for people (eval videos): robosuite's visual meshes, never what the policy sees."""
        self._check_camera(camera)
        return self.sim.video_frame(camera, height, width)

    def close(self) -> None:
        """Ends the episode; the renderer stays with the task's shared sim (``task.close()``)."""
        self._renderer = None
