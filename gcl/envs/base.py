"""The task interface shared by every simulated benchmark (paper §6.1) and manipulation task.

A :class:`Task` describes one problem: the state vector x_t the controllers and the cost see
(with names), the action u_t, the control rate, 4 train + 4 test :class:`Condition` s, the
ground-truth cost c(x_t, u_t) used to make demonstrations and to score results (never shown to
the learner), a success test and an expert. :func:`rollout` runs any policy for T steps.

Tasks whose target is not in the state (``reach_visual``, where it is only visible in the
camera image) need the condition to score a trajectory, so ``true_cost``, ``success`` and
``final_distance`` take ``condition`` as a required argument on every task.
"""

from __future__ import annotations

import abc
import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

from gcl.errors import UserError
from gcl.files import jsonable
from gcl.splits import DRAW_STREAMS, FIXED

Policy = Callable[[int, np.ndarray, "np.ndarray | None"], np.ndarray]
# the streams of a task's condition draws (gcl.splits.DRAW_STREAMS): extra training conditions, the
# validation split (tuning only), and the draws ``eval --conditions random`` asks for with its own seed
VAL_CONDITIONS = 4
_TASK_SEED = 20160620  # fixes the drawn train/val conditions of every task, so they are part of it


@dataclass(frozen=True)
class Condition:
    """One initial state / goal placement of a task (paper §6.1: "different starting conditions").

    ``params`` holds plain floats and tuples of floats (JSON-serialisable); what they mean is
    task-specific (e.g. ``start`` for nav2d, ``target`` for reach_visual).
    """

    task: str
    split: str
    index: int
    params: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def name(self) -> str:
        """A stable identifier, e.g. ``nav2d/train/2``."""
        return f"{self.task}/{self.split}/{self.index}"

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready description (for manifests and dataset metadata)."""
        return {"task": self.task, "split": self.split, "index": self.index, "params": jsonable(self.params)}


class Env(Protocol):
    """A live simulator for one condition: ``reset() -> x0``, ``step(u) -> x``, ``render``, ``close``.

    An env may also score itself with ``reward() -> float`` (of the last step) and ``success() -> bool``
    (in the current state); :func:`rollout` then records both. An env whose ``render`` is drawn for
    speed (the frames a policy sees) may add ``render_video(camera, height, width)``: a frame for
    people, in the simulator's full look (:func:`rollout` records it with ``video_camera``).
    """

    def reset(self) -> np.ndarray: ...

    def step(self, u: np.ndarray) -> np.ndarray: ...

    def render(self, camera: str, height: int, width: int) -> np.ndarray: ...

    def close(self) -> None: ...


class Task(abc.ABC):
    """A benchmark task: state/action spaces, conditions, ground-truth cost, success test, expert."""

    name: str
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    horizon: int
    dt: float
    cameras: tuple[str, ...] = ()
    action_low: np.ndarray
    action_high: np.ndarray

    @property
    def dX(self) -> int:
        """State dimension."""
        return len(self.state_names)

    @property
    def dU(self) -> int:
        """Action dimension."""
        return len(self.action_names)

    @property
    def fps(self) -> float:
        """Control rate in Hz (1 / dt)."""
        return 1.0 / self.dt

    @abc.abstractmethod
    def fixed_conditions(self, split: str) -> list[Condition]:
        """The task's fixed conditions of ``split`` (``"train"`` or ``"test"``; 4 each on the built-in tasks)."""

    @abc.abstractmethod
    def draw_condition(self, rng: np.random.Generator) -> dict[str, Any]:
        """Parameters of one condition drawn from the task's distribution of conditions (the region its
        fixed conditions come from: starts, targets, hole positions, object poses)."""

    def admits(self, condition: Condition) -> bool:
        """Whether a draw belongs to the distribution (default: every draw does). A task whose expert
        cannot solve some draws (reacher3: a start pose touching an obstacle) leaves them out, so every
        drawn condition, trained or scored, is one the expert demonstrates."""
        return True

    def conditions(self, split: str, count: int | None = None) -> list[Condition]:
        """The conditions of ``split``: ``train`` and ``test`` are the fixed ones (``count`` beyond the
        fixed training conditions appends draws of the task's own, fixed stream); ``val`` is
        :data:`VAL_CONDITIONS` (or ``count``) fixed draws, for tuning only."""
        self._check_split(split)
        if split == "val":
            return self._drawn("val", VAL_CONDITIONS if count is None else int(count), _TASK_SEED)
        fixed = self.fixed_conditions(split)
        if count is None or count <= len(fixed) or split == "test":
            return fixed if count is None else fixed[: int(count)]
        return fixed + self._drawn("train", int(count) - len(fixed), _TASK_SEED, start=len(fixed))

    def random_conditions(self, count: int, seed: int) -> list[Condition]:
        """``count`` conditions ``random/0..count-1`` drawn with ``seed`` from the task's distribution,
        none of them equal to a fixed train, val or test condition (``eval --conditions random``)."""
        return self._drawn("random", int(count), int(seed))

    def _drawn(self, stream: str, count: int, seed: int, start: int = 0) -> list[Condition]:
        """Draws ``start..start+count-1`` of a stream; the sequence depends only on the task, stream
        and seed, so condition i is the same whatever ``count`` asks for."""
        split = "train" if stream == "train" else stream
        cache = self.__dict__.setdefault("_draws", {})
        key = (stream, seed)
        have = cache.setdefault(key, [])
        taken = None
        rng = self.__dict__.setdefault("_draw_rngs", {}).setdefault(
            key, np.random.default_rng([seed, DRAW_STREAMS.index(stream), _name_code(self.name)]))
        while len(have) < start + count:
            if taken is None:
                taken = {_params_key(c.params) for split in ("train", "test") for c in self.fixed_conditions(split)}
                if stream == "random":
                    taken |= {_params_key(c.params) for c in self.conditions("val")}
            params = jsonable(self.draw_condition(rng))
            if _params_key(params) in taken:
                continue
            taken.add(_params_key(params))
            if not self.admits(Condition(self.name, split, start + len(have), dict(params))):
                continue
            have.append(params)
        return [Condition(self.name, split, start + i, dict(have[start + i])) for i in range(count)]

    @abc.abstractmethod
    def make_env(self, condition: Condition) -> Env:
        """A simulator for ``condition``; ``reset()`` always returns the same x0 for it."""

    @abc.abstractmethod
    def true_cost(self, X: np.ndarray, U: np.ndarray, condition: Condition) -> np.ndarray:
        """Ground-truth per-step cost c(x_t, u_t), shape (N, T); never given to the learner."""

    @abc.abstractmethod
    def final_distance(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        """Distance of the final state to the goal, shape (N,) (the metric of paper Fig. 2)."""

    @abc.abstractmethod
    def success(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        """Per-trajectory success test, shape (N,) bool."""

    @abc.abstractmethod
    def expert(self, condition: Condition, rng: np.random.Generator, noise: float | None = None) -> "Expert":
        """A demonstrator for ``condition``: ``expert(t, x[, frame]) -> u``.

        ``rng`` draws Gaussian action noise of ``noise`` × half the action range (the task's
        ``demo_noise`` when None; 0 gives the noise-free expert) for demonstration diversity.
        """

    def close(self) -> None:
        """Free what the task holds across episodes (robosuite tasks: their renderers)."""

    # -- shared helpers -------------------------------------------------------------------
    def cached_plan(self, condition: Condition, plan: Callable[[Condition], Any]) -> Any:
        """``plan(condition)``, computed once per distinct condition (its JSON) on this task."""
        self._check_condition(condition)
        cache = self.__dict__.setdefault("_plans", {})
        key = json.dumps(condition.to_json(), sort_keys=True)
        if key not in cache:
            cache[key] = plan(condition)
        return cache[key]

    def condition(self, split: str, index: int) -> Condition:
        """The condition ``index`` of ``split`` (a training index past the fixed ones, or any val
        index, is a draw)."""
        conds = self.conditions(split, count=max(index + 1, VAL_CONDITIONS) if split == "val"
                                else index + 1 if split == "train" else None)
        if not 0 <= index < len(conds):
            raise UserError(f"task {self.name}: condition {split}/{index}: index out of range 0..{len(conds) - 1}")
        return conds[index]

    def _check_split(self, split: str) -> None:
        if split not in FIXED:
            raise UserError(f"task {self.name}: split: {split!r} is not one of {tuple(map(str, FIXED))}")

    def _check_X(self, X: np.ndarray, what: str = "X") -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 2:
            X = X[None]
        if X.ndim != 3 or X.shape[-1] != self.dX:
            raise UserError(f"task {self.name}: {what}: expected shape (N, T, {self.dX}), got {X.shape}")
        return X

    def _check_U(self, U: np.ndarray, X: np.ndarray) -> np.ndarray:
        U = np.asarray(U, dtype=np.float64)
        if U.ndim == 2:
            U = U[None]
        if U.ndim != 3 or U.shape[-1] != self.dU or U.shape[:2] != X.shape[:2]:
            raise UserError(f"task {self.name}: U: expected shape {X.shape[:2] + (self.dU,)}, got {U.shape}")
        return U

    def _check_condition(self, condition: Condition) -> None:
        if condition.task != self.name:
            raise UserError(f"task {self.name}: condition {condition.name}: belongs to another task")

    def check_action(self, u: np.ndarray) -> np.ndarray:
        """Validate one action (shape (dU,), finite) and clip it to [action_low, action_high]."""
        u = np.asarray(u, dtype=np.float64).reshape(-1)
        if u.shape != (self.dU,):
            raise UserError(f"task {self.name}: action: expected shape ({self.dU},), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise UserError(f"task {self.name}: action: contains NaN or inf")
        return np.clip(u, self.action_low, self.action_high)

    def __repr__(self) -> str:
        return f"<Task {self.name} dX={self.dX} dU={self.dU} T={self.horizon} dt={self.dt}>"


class Expert(abc.ABC):
    """A demonstrator ``u = expert(t, x[, frame])`` with optional Gaussian action noise.

    Subclasses implement :meth:`act`; ``noise_std`` (in action units, drawn from ``rng``) gives
    the demonstrations their spread, as the paper's demos from a noisy learned policy (§6.1).
    """

    def __init__(self, task: Task, rng: np.random.Generator | None, noise_std: float = 0.0):
        self.task = task
        self.rng = rng
        self.noise_std = float(noise_std)

    @abc.abstractmethod
    def act(self, t: int, x: np.ndarray) -> np.ndarray:
        """The noise-free expert action at step t."""

    def __call__(self, t: int, x: np.ndarray, frame: np.ndarray | None = None) -> np.ndarray:
        u = np.asarray(self.act(t, np.asarray(x, dtype=np.float64)), dtype=np.float64)
        if self.noise_std > 0.0 and self.rng is not None:
            half_range = (self.task.action_high - self.task.action_low) / 2.0
            u = u + self.noise_std * half_range * self.rng.standard_normal(u.shape)
        return np.clip(u, self.task.action_low, self.task.action_high)


@dataclass
class Rollout:
    """One trajectory τ = {x_1,u_1,…,x_T,u_T} (u_t acts on x_t) and optional camera frames; for an env
    that scores itself (``Env.reward`` and ``Env.success``, dataset tasks), its T−1 step rewards and
    whether its own success check held at the end; ``video`` the frames for people (``video_camera``)."""

    X: np.ndarray
    U: np.ndarray
    frames: np.ndarray | None = None
    rewards: np.ndarray | None = None
    succeeded: bool | None = None
    video: np.ndarray | None = None


#: (height, width) of the frames :func:`rollout` records for people (``video_camera``).
VIDEO_SIZE = (384, 512)


def rollout(
    task: Task,
    condition: Condition,
    policy: Policy,
    camera: str | tuple[str, ...] | None = None,
    image_size: tuple[int, int] = (64, 64),
    rng: np.random.Generator | None = None,
    video_camera: str | None = None,
    video_size: tuple[int, int] = VIDEO_SIZE,
) -> Rollout:
    """Run ``policy(t, x_t, frame_t | None) -> u_t`` for T steps from the condition's x0.

    ``camera`` a tuple of several names: each step renders every one and the policy gets their
    frames as a tuple in that order; ``Rollout.frames`` holds the first camera's. ``video_camera``
    also records a frame of ``video_size`` per step for people in ``Rollout.video`` (the env's
    ``render_video`` where it has one, else its ``render``); the policy never sees it.

    U records the action the policy returned (so controller densities q(u_t|x_t) are evaluated on
    what was sampled); the simulator applies it clipped to the action bounds. ``rng`` is accepted
    for tasks with stochastic resets (ours are deterministic) and is otherwise unused.
    """
    del rng
    views = (camera,) if isinstance(camera, str) else tuple(camera or ())
    for view in views + ((video_camera,) if video_camera is not None else ()):
        if view not in task.cameras:
            raise UserError(f"task {task.name}: camera: {view!r} not among {task.cameras or '(no cameras)'}")
    H, W = (int(image_size[0]), int(image_size[1]))
    T = task.horizon
    X = np.zeros((T, task.dX))
    U = np.zeros((T, task.dU))
    frames = np.zeros((T, H, W, 3), dtype=np.uint8) if views else None
    vh, vw = (int(video_size[0]), int(video_size[1]))
    video = np.zeros((T, vh, vw, 3), dtype=np.uint8) if video_camera is not None else None
    env = task.make_env(condition)
    draw_video = getattr(env, "render_video", None) or env.render
    scored = callable(getattr(env, "reward", None)) and callable(getattr(env, "success", None))
    rewards = np.zeros(T - 1) if scored else None
    try:
        x = env.reset()
        for t in range(T):
            shots = tuple(env.render(view, H, W) for view in views)
            frame = shots if len(shots) > 1 else shots[0] if shots else None
            if frames is not None:
                frames[t] = shots[0]
            if video is not None:
                video[t] = draw_video(video_camera, vh, vw)
            u = np.asarray(policy(t, x, frame), dtype=np.float64).reshape(-1)
            if u.shape != (task.dU,) or not np.all(np.isfinite(u)):
                raise UserError(f"task {task.name}: condition {condition.name}: step {t}: action: "
                                f"policy returned shape {u.shape} or non-finite values")
            X[t], U[t] = x, u
            if t < T - 1:
                x = env.step(u)
                if rewards is not None:
                    rewards[t] = env.reward()
        succeeded = bool(env.success()) if scored else None
    finally:
        env.close()
    return Rollout(X=X, U=U, frames=frames, rewards=rewards, succeeded=succeeded, video=video)


def _name_code(name: str) -> int:
    """A stable integer of a task name (Python's ``hash`` of a str changes between processes)."""
    return int.from_bytes(name.encode()[:8].ljust(8, b"\0"), "little")


def _params_key(params: dict[str, Any]) -> str:
    return json.dumps(jsonable(params), sort_keys=True)


def uniform_box(rng: np.random.Generator, low: tuple[float, ...], high: tuple[float, ...],
                decimals: int = 4) -> tuple[float, ...]:
    """One point drawn uniformly from the box [low, high], rounded (conditions are plain JSON floats)."""
    return tuple(round(float(v), decimals) for v in rng.uniform(np.asarray(low), np.asarray(high)))


def gaussian_bump(d2: np.ndarray, height: float, radius: float) -> np.ndarray:
    """h · exp(−d² / (2 r²)): the obstacle term of the navigation cost (Levine & Koltun 2012)."""
    return height * np.exp(-d2 / (2.0 * radius * radius))


def peg_cost(d2: np.ndarray, w: float, v: float, alpha: float) -> np.ndarray:
    """w·d² + v·log(d² + α): the peg-insertion cost of paper §6.1."""
    return w * d2 + v * np.log(d2 + alpha)


def grid_conditions(task: str, split: str, values: list[dict[str, Any]]) -> list[Condition]:
    """Conditions ``task/split/i`` from a list of parameter dicts."""
    return [Condition(task=task, split=split, index=i, params=p) for i, p in enumerate(values)]


def angle_wrap(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (−π, π]."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi
