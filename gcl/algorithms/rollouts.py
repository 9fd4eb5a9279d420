"""Sampling trajectories from linear-Gaussian controllers (Algorithm 1, line 3: D_traj ~ q_k(τ)).

The controller and the cost see the *augmented* state z_t = [x_t, f_t, ḟ_t]: the task state plus,
when the run uses vision, the feature points f_t of the spatial autoencoder and their velocities
(paper §6.2, Finn et al. 2016), computed from the live camera frame by the same
:class:`gcl.perception.FeatureTracker` code that produced the demo features.

:func:`sample_batch` draws every condition's rollouts of an iteration at once, each rollout a job
of the active :mod:`gcl.algorithms.executor` (worker processes or Ray actors) with its own seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcl.envs import Condition, Task, rollout
from gcl.envs.base import VIDEO_SIZE
from gcl.algorithms.executor import current
from gcl.policy import LinearGaussianController


@dataclass
class LiveFeatures:
    """Feature points of live camera frames: an encoder, the camera(s) it was trained on and its
    image size. ``camera`` is the first camera (videos show it); ``cameras`` all of them, in the
    encoder's order (its points are concatenated camera by camera)."""

    encoder: Any
    camera: str
    image_size: tuple[int, int]
    dt: float

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(getattr(self.encoder, "cameras", ())) or (self.camera,)

    @property
    def view(self) -> str | tuple[str, ...]:
        """What :func:`gcl.envs.rollout` renders: the camera, or the tuple of cameras."""
        return self.cameras if len(self.cameras) > 1 else self.cameras[0]

    def tracker(self) -> Any:
        """A fresh :class:`gcl.perception.FeatureTracker` (its Kalman filter restarts at each rollout)."""
        from gcl.perception import FeatureTracker

        return FeatureTracker(self.encoder, self.dt)


@dataclass
class Samples:
    """M trajectories of one condition: Z (M,T,dZ) augmented states, U (M,T,dU), X (M,T,dX) task states;
    for a task scored by its env, the step rewards (M, T−1) and the env's success per trajectory (M,)."""

    Z: np.ndarray
    U: np.ndarray
    X: np.ndarray
    rewards: np.ndarray | None = None
    successes: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.U.shape[0])


@dataclass
class Trajectory:
    """One rollout: z_t, u_t, x_t, and what the camera and the env reported along it (``video``: the
    frames recorded for people, apart from the ``frames`` the policy saw)."""

    Z: np.ndarray
    U: np.ndarray
    X: np.ndarray
    frames: np.ndarray | None = None
    points: np.ndarray | None = None
    rewards: np.ndarray | None = None
    succeeded: bool | None = None
    video: np.ndarray | None = None


def sample_trajectory(task: Task, condition: Condition, controller: LinearGaussianController,
                      rng: np.random.Generator, vision: LiveFeatures | None = None,
                      stochastic: bool = True, camera: str | None = None,
                      image_size: tuple[int, int] = (64, 64), video_camera: str | None = None,
                      video_size: tuple[int, int] = VIDEO_SIZE) -> Trajectory:
    """One rollout of u_t = K_t z_t + k_t + chol(Σ_t) ε_t.

    With ``vision`` the frames come from its camera(s) at its image size; otherwise ``camera`` (if
    given) only records frames and the controller sees the task state alone. ``video_camera``
    records frames of ``video_size`` for people as well (``Trajectory.video``), rendered apart from
    the policy's, so vision never changes what the video shows.
    """
    tracker = vision.tracker() if vision is not None else None
    if tracker is not None:
        tracker.reset()
        camera, image_size = vision.view, vision.image_size
    T, dU = controller.horizon, controller.dU
    Z = np.zeros((T, controller.dX))
    U = np.zeros((T, dU))
    points: list[np.ndarray] = []

    def policy(t: int, x: np.ndarray, frame: np.ndarray | None) -> np.ndarray:
        if tracker is not None:
            f, fdot = tracker(frame)
            points.append(np.asarray(f, dtype=np.float64))
            z = np.concatenate([np.asarray(x, dtype=np.float64), f, fdot])
        else:
            z = np.asarray(x, dtype=np.float64)
        Z[t] = z
        noise = rng.standard_normal(dU) if stochastic else None
        U[t] = controller.action(t, z, noise)
        return U[t]

    result = rollout(task, condition, policy, camera=camera, image_size=image_size, rng=rng,
                     video_camera=video_camera, video_size=video_size)
    return Trajectory(Z, U, result.X, result.frames, np.stack(points) if points else None, result.rewards,
                      result.succeeded, result.video)


def sample_condition(task: Task, condition: Condition, controller: LinearGaussianController, n: int,
                     rng: np.random.Generator, vision: LiveFeatures | None = None,
                     stochastic: bool = True) -> Samples:
    """Draw ``n`` trajectories from q(τ) = p(x_1) Π_t p(x_{t+1}|x_t,u_t) q(u_t|z_t) on ``condition``,
    one after another in this process, all from the one stream ``rng``."""
    return stack_trajectories([sample_trajectory(task, condition, controller, rng, vision, stochastic) for _ in range(n)])


def stack_trajectories(out: list[Trajectory]) -> Samples:
    """One :class:`Samples` of several rollouts of one condition (rewards and successes when every
    rollout was scored by its env)."""
    scored = all(o.rewards is not None for o in out)
    return Samples(Z=np.stack([o.Z for o in out]), U=np.stack([o.U for o in out]), X=np.stack([o.X for o in out]),
                   rewards=np.stack([o.rewards for o in out]) if scored else None,
                   successes=np.array([bool(o.succeeded) for o in out]) if scored else None)


@dataclass(frozen=True)
class SampleRequest:
    """Rollouts of ``controller`` on ``condition``, one per seed: rollout j draws its action noise
    from ``np.random.default_rng(seeds[j])`` alone, so it is the same wherever and whenever it runs."""

    condition: Condition
    controller: LinearGaussianController
    seeds: tuple[tuple[int, ...], ...]
    stochastic: bool = True


def rollout_seeds(n: int, *prefix: int, stream: int = 0) -> tuple[tuple[int, ...], ...]:
    """Seeds ``(*prefix, j, stream)`` of rollouts j = 0..n−1, e.g. prefix (seed, iteration, condition)."""
    return tuple((*(int(p) for p in prefix), j, int(stream)) for j in range(int(n)))


def sample_batch(task: Task, requests: Sequence[SampleRequest], vision: LiveFeatures | None = None,
                 executor: Any = None) -> list[Samples]:
    """Every request's trajectories (Algorithm 1, line 3, on all conditions at once), one
    :class:`Samples` per request, each rollout a job of ``executor`` (default: the active one,
    :func:`gcl.algorithms.executor.current`). The result does not depend on the executor."""
    ex = executor if executor is not None else current()
    jobs = [(r.condition, r.controller, seed, r.stochastic) for r in requests for seed in r.seeds]
    done = ex.map(rollout_job, jobs, setup=ex.setup_for(task, vision))
    out, start = [], 0
    for r in requests:
        out.append(stack_trajectories(done[start:start + len(r.seeds)]))
        start += len(r.seeds)
    return out


def rollout_job(context: Any, condition: Condition, controller: LinearGaussianController, seed: tuple[int, ...],
                stochastic: bool = True) -> Trajectory:
    """One rollout of a :class:`SampleRequest` on a worker's task and encoder (``context``); its
    frames stay in the worker."""
    traj = sample_trajectory(context.task, condition, controller, np.random.default_rng(list(seed)),
                             context.features, stochastic)
    return Trajectory(traj.Z, traj.U, traj.X, rewards=traj.rewards, succeeded=traj.succeeded)


def warm_up(context: Any, condition: Condition) -> None:
    """Build a worker's simulator and renderer (and run its encoder once) on ``condition``."""
    initial_state(context.task, condition, context.features)


def initial_state(task: Task, condition: Condition, vision: LiveFeatures | None = None) -> np.ndarray:
    """The augmented z_0 of a condition: x_0 and the tracker's output on the first frame."""
    env = task.make_env(condition)
    try:
        x0 = np.asarray(env.reset(), dtype=np.float64)
        if vision is None:
            return x0
        frame = tuple(env.render(c, vision.image_size[0], vision.image_size[1]) for c in vision.cameras)
    finally:
        env.close()
    tracker = vision.tracker()
    tracker.reset()
    f, fdot = tracker(frame)
    return np.concatenate([x0, f, fdot])


def nearest_condition(z0: np.ndarray, starts: dict[int, np.ndarray]) -> int:
    """The key of ``starts`` (condition index → z_0) nearest to ``z0`` in Euclidean distance."""
    return min(starts, key=lambda c: float(np.linalg.norm(starts[c] - z0)))


def score(task: Task, condition: Condition, samples: Samples) -> dict[str, float]:
    """Ground-truth scores of samples (never shown to the learner): mean Σ_t c(x_t,u_t), success and
    final distance; for a task scored by its env, its success check and the mean reward sum (as
    ``reward``, with ``true_cost`` = −reward so lower is better everywhere)."""
    if samples.rewards is not None:
        reward = float(np.mean(samples.rewards.sum(axis=1)))
        return {"true_cost": -reward, "reward": reward, "success_rate": float(np.mean(samples.successes))}
    cost = task.true_cost(samples.X, samples.U, condition).sum(axis=1)
    return {
        "true_cost": float(np.mean(cost)),
        "success_rate": float(np.mean(task.success(samples.X, condition))),
        "final_distance": float(np.mean(task.final_distance(samples.X, condition))),
    }


METRICS = ("true_cost", "success_rate", "final_distance", "reward")


def mean_scores(records: list[dict[str, Any]], keys: tuple[str, ...] = METRICS) -> dict[str, float]:
    """The mean of each score the records have (a dataset task has no final distance)."""
    return {k: float(np.mean([r[k] for r in records])) for k in keys if records and all(k in r for r in records)}
