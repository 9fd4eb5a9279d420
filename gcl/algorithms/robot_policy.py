"""The global policy π_θ as a robot policy: ``RobotPolicy.act(t, x, frame) -> u`` on the live robot state.

π_θ is the network of mirror-descent guided policy search (:mod:`gcl.policy.global_policy`): it acts
from the task state x_t and, when the run used vision, from the camera frame through the run's own
spatial autoencoder (feature points and their velocities, tracked across the episode), so it serves
any condition, not only the trained ones. :func:`gcl.pipelines.run_dir.load_robot_policy` loads one
from a run directory.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gcl.envs import Condition, Task, rollout
from gcl.envs.base import VIDEO_SIZE
from gcl.errors import UserError
from gcl.algorithms.rollouts import LiveFeatures, Samples, Trajectory, stack_trajectories

class RobotPolicy:
    """``act(t, x, frame) -> u``: the global policy on the live state (and camera frame with vision).

    Feature velocities are tracked over the episode: a call with ``t == 0`` starts a new one.
    ``noise`` (a generator) samples u ~ π_θ(u|o) instead of taking its mean."""

    def __init__(self, policy: Any, task: Task, features: LiveFeatures | None) -> None:
        self.policy, self.task, self.features = policy, task, features
        self._tracker = None
        self.last_z: np.ndarray | None = None
        self.last_points: np.ndarray | None = None

    @property
    def camera(self) -> str | None:
        """The camera the policy looks through (None: it acts on the state alone)."""
        return None if self.features is None else self.features.camera

    def observation(self, t: int, x: np.ndarray, frame: np.ndarray | None) -> np.ndarray:
        """z_t: x_t and, with vision, the tracked feature points and velocities of ``frame``."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        if self.features is None:
            return x
        if frame is None:
            raise UserError(f"policy of task {self.task.name}: step {t}: frame: the policy needs the "
                            f"{self.features.camera!r} camera image")
        if t == 0 or self._tracker is None:
            self._tracker = self.features.tracker()
            self._tracker.reset()
        f, fdot = self._tracker(frame)
        self.last_points = np.asarray(f, dtype=np.float64)
        return np.concatenate([x, self.last_points, np.asarray(fdot, dtype=np.float64)])

    def act(self, t: int, x: np.ndarray, frame: np.ndarray | None = None,
            noise: np.random.Generator | None = None) -> np.ndarray:
        z = self.observation(t, x, frame)
        self.last_z = z
        eps = None if noise is None else noise.standard_normal(self.policy.dU)
        return np.clip(self.policy.act(t, z, eps), self.task.action_low, self.task.action_high)

    __call__ = act


def policy_trajectory(task: Task, condition: Condition, policy: RobotPolicy, rng: np.random.Generator | None = None,
                      camera: str | None = None, image_size: tuple[int, int] = (64, 64),
                      video_camera: str | None = None, video_size: tuple[int, int] = VIDEO_SIZE) -> Trajectory:
    """One rollout of the global policy (its mean; ``rng`` given: sampled) on ``condition``; frames are
    recorded from the policy's own camera(s) (the first one's kept), or ``camera`` when it has none;
    ``video_camera`` records frames of ``video_size`` for people apart from them (``Trajectory.video``)."""
    T = task.horizon
    Z: list[np.ndarray] = []
    points: list[np.ndarray] = []
    if policy.camera is not None:
        camera, image_size = policy.features.view, policy.features.image_size

    def act(t: int, x: np.ndarray, frame: np.ndarray | None) -> np.ndarray:
        u = policy.act(t, x, frame if policy.camera is not None else None, noise=rng)
        Z.append(policy.last_z)
        if policy.last_points is not None:
            points.append(policy.last_points)
        return u

    result = rollout(task, condition, act, camera=camera, image_size=image_size, video_camera=video_camera,
                     video_size=video_size)
    if len(Z) != T:  # pragma: no cover - rollout calls the policy once per step
        raise UserError(f"task {task.name}: rollout: {len(Z)} policy calls for T={T}")
    return Trajectory(np.stack(Z), result.U, result.X, result.frames, np.stack(points) if points else None,
                      result.rewards, result.succeeded, result.video)


def sample_policy(task: Task, condition: Condition, policy: RobotPolicy, n: int,
                  rng: np.random.Generator | None = None) -> Samples:
    """``n`` rollouts of the global policy on ``condition`` sampled with ``rng``; without ``rng``, its
    mean: one rollout, since a task's reset is deterministic (``Task.make_env``)."""
    return stack_trajectories([policy_trajectory(task, condition, policy, rng)
                               for _ in range(n if rng is not None else 1)])
