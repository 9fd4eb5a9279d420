"""Plain-MuJoCo tasks (our own MJCF in ``gcl/envs/assets``): episode env and a computed-torque expert.

The arm tasks of paper §6.1 are torque-controlled at 20 Hz. Each episode loads its own
``MjModel`` (milliseconds for these models) so conditions that move bodies (the peg hole)
never leak into each other. The expert is a computed-torque controller
τ = M(q)(q̈_ref + K_p (q_ref − q) + K_d (q̇_ref − q̇)) + b(q, q̇) − τ_passive tracking a minimum-jerk joint
trajectory (the envs' own code, no policy imports).
"""

from __future__ import annotations

import abc
from pathlib import Path

import mujoco
import numpy as np

from gcl.envs.base import Condition, Expert, Task
from gcl.errors import UserError
from gcl.render import CameraRenderer

ASSETS = Path(__file__).with_name("assets")


class MujocoTask(Task):
    """A task on one MJCF file; subclasses place the condition and read the state."""

    xml_name: str
    nq_arm: int

    def __init__(self) -> None:
        self.base_model = mujoco.MjModel.from_xml_path(str(ASSETS / self.xml_name))
        self.frame_skip = max(1, int(round(self.dt / float(self.base_model.opt.timestep))))

    def load_model(self, condition: Condition) -> mujoco.MjModel:
        """A fresh copy of the MJCF model, configured for ``condition`` (:meth:`configure_model`)."""
        self._check_condition(condition)
        model = mujoco.MjModel.from_xml_path(str(ASSETS / self.xml_name))
        self.configure_model(model, condition)
        return model

    def configure_model(self, model: mujoco.MjModel, condition: Condition) -> None:
        """Move condition-dependent bodies/sites (default: nothing)."""

    @abc.abstractmethod
    def initial_qpos(self, condition: Condition) -> np.ndarray:
        """Joint positions at reset."""

    @abc.abstractmethod
    def state(self, model: mujoco.MjModel, data: mujoco.MjData, condition: Condition) -> np.ndarray:
        """x_t from the simulator (first ``nq_arm`` entries q, the next ``nq_arm`` q̇)."""

    def make_env(self, condition: Condition) -> "MujocoEnv":
        return MujocoEnv(self, condition)


class MujocoEnv:
    """One episode of a :class:`MujocoTask` with torque control and camera frames."""

    def __init__(self, task: MujocoTask, condition: Condition):
        self.task = task
        self.condition = condition
        self.model = task.load_model(condition)
        self.data = mujoco.MjData(self.model)
        self._renderer: CameraRenderer | None = None
        self._video_renderer: CameraRenderer | None = None

    def reset(self) -> np.ndarray:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[: self.task.nq_arm] = self.task.initial_qpos(self.condition)
        mujoco.mj_forward(self.model, self.data)
        return self.task.state(self.model, self.data, self.condition)

    def step(self, u: np.ndarray) -> np.ndarray:
        self.data.ctrl[:] = self.task.check_action(u)
        mujoco.mj_step(self.model, self.data, nstep=self.task.frame_skip)
        return self.task.state(self.model, self.data, self.condition)

    def render(self, camera: str, height: int, width: int) -> np.ndarray:
        if camera not in self.task.cameras:
            raise UserError(f"task {self.task.name}: camera: {camera!r} not among {self.task.cameras}")
        if self._renderer is None:
            self._renderer = CameraRenderer(self.model, self.data, fast=True)
        return self._renderer.render(camera, height, width)

    def render_video(self, camera: str, height: int, width: int) -> np.ndarray:
        """A frame for people (eval videos): the model's own visual settings, reflections drawn."""
        if camera not in self.task.cameras:
            raise UserError(f"task {self.task.name}: camera: {camera!r} not among {self.task.cameras}")
        if self._video_renderer is None:
            self._video_renderer = CameraRenderer(self.model, self.data, fast=False)
        return self._video_renderer.render(camera, height, width)

    def close(self) -> None:
        for renderer in (self._renderer, self._video_renderer):
            if renderer is not None:
                renderer.close()
        self._renderer = self._video_renderer = None


def min_jerk(q0: np.ndarray, q1: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk interpolation at phase s ∈ [0, 1]: (q, dq/ds, d²q/ds²)."""
    s = float(np.clip(s, 0.0, 1.0))
    d = q1 - q0
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    dp = 30 * s**2 - 60 * s**3 + 30 * s**4
    ddp = 60 * s - 180 * s**2 + 120 * s**3
    return q0 + p * d, dp * d, ddp * d


class ComputedTorqueExpert(Expert):
    """Tracks joint waypoints (min-jerk segments of ``durations`` seconds) by computed torque."""

    def __init__(self, task: MujocoTask, condition: Condition, waypoints: list[np.ndarray],
                 durations: list[float], rng: np.random.Generator | None, noise_std: float,
                 kp: float = 100.0, kd: float = 20.0):
        super().__init__(task, rng, noise_std)
        self.mtask = task
        self.model = task.load_model(condition)
        self.data = mujoco.MjData(self.model)
        self.waypoints = [np.asarray(w, dtype=np.float64) for w in waypoints]
        self.durations = list(durations)
        self.kp, self.kd = kp, kd
        self._M = np.zeros((self.model.nv, self.model.nv))

    def reference(self, time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_ref, q̇_ref, q̈_ref) at ``time`` seconds."""
        start = 0.0
        for (a, b), dur in zip(zip(self.waypoints[:-1], self.waypoints[1:]), self.durations):
            if time < start + dur:
                q, dq, ddq = min_jerk(a, b, (time - start) / dur)
                return q, dq / dur, ddq / dur**2
            start += dur
        n = self.waypoints[-1].shape[0]
        return self.waypoints[-1], np.zeros(n), np.zeros(n)

    def act(self, t: int, x: np.ndarray) -> np.ndarray:
        n = self.mtask.nq_arm
        q, dq = x[:n], x[n : 2 * n]
        q_ref, dq_ref, ddq_ref = self.reference(t * self.mtask.dt)
        self.data.qpos[:n], self.data.qvel[:n] = q, dq
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_fullM(self.model, self._M, self.data.qM)
        acc = ddq_ref + self.kp * (q_ref - q) + self.kd * (dq_ref - dq)
        return self._M[:n, :n] @ acc + self.data.qfrc_bias[:n] - self.data.qfrc_passive[:n]
