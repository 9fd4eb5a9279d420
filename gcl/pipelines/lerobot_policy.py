"""A trained run behind lerobot's policy interface: ``gcl.load_policy(run_dir)``.

lerobot's evaluation and robot loops call ``policy.reset()`` at the start of an episode and
``policy.select_action(batch)`` once per step on a batch of observations (``observation.state``
(B, dX), and ``observation.environment_state`` where the run used feature points: the kept points
then their velocities, the layout of ``features --write-dataset``; or, instead, the run's camera
frames ``observation.images.<camera>``, which the run's own encoder and Kalman filter track over the
episode, one tracker per row, as on the robot), and read
``policy.config.input_features`` / ``output_features`` (lerobot ``PolicyFeature``s). The variants are
those of ``eval`` (:data:`gcl.pipelines.evaluate.VARIANTS`):

- ``global``: π_θ's mean (MDGPS or behaviour cloning), on any start;
- ``controller``: q_I's mean, the learned time-varying linear-Gaussian controller, u_t = K_t z_t + k_t;
- ``initial``: q_0's mean.

Every variant is time-indexed (π_θ sees t/T with ``gps.time_input``): the policy counts its calls
from ``reset()`` and keeps the count between them. Past the run's horizon T the last step's gains are
used. A controller belongs to one trained condition: at the first step of an episode each row of the
batch takes the trained condition whose initial state is nearest to its observation (as ``eval``
does on an untrained condition), unless ``condition`` names one. Actions are clipped to the task's
bounds, as the simulator applies them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcl.algorithms.rollouts import initial_state, nearest_condition
from gcl.datasets.feature_dataset import ENV_STATE_KEY
from gcl.errors import UserError
from gcl.pipelines.run_dir import TrainedRun, load_run

STATE_KEY = "observation.state"  # lerobot's OBS_STATE
ACTION_KEY = "action"  # lerobot's ACTION
IMAGE_PREFIX = "observation.images."  # lerobot's OBS_IMAGES + "."
POLICY_VARIANTS = ("global", "controller", "initial")


@dataclass
class PolicyConfig:
    """What lerobot reads of a policy's config: its features, steps per call and device."""

    type: str
    input_features: dict[str, Any]
    output_features: dict[str, Any]
    horizon: int
    state_names: list[str] = field(default_factory=list)
    action_names: list[str] = field(default_factory=list)
    n_obs_steps: int = 1
    n_action_steps: int = 1
    device: str = "cpu"

    @property
    def robot_state_feature(self) -> Any:
        return self.input_features.get(STATE_KEY)

    @property
    def env_state_feature(self) -> Any:
        return self.input_features.get(ENV_STATE_KEY)

    @property
    def action_feature(self) -> Any:
        return self.output_features.get(ACTION_KEY)


def _config(run: TrainedRun, variant: str, dZ: int) -> PolicyConfig:
    from lerobot.configs.types import FeatureType, PolicyFeature

    task = run.task
    inputs = {STATE_KEY: PolicyFeature(FeatureType.STATE, (task.dX,))}
    if dZ > task.dX:
        inputs[ENV_STATE_KEY] = PolicyFeature(FeatureType.ENV, (dZ - task.dX,))
    return PolicyConfig(type=f"gcl_{variant}", input_features=inputs,
                        output_features={ACTION_KEY: PolicyFeature(FeatureType.ACTION, (task.dU,))},
                        horizon=task.horizon, state_names=list(task.state_names),
                        action_names=list(task.action_names))


class RunPolicy:
    """``reset()``, ``select_action(batch) -> (B, dU)`` tensor: one variant of a trained run."""

    name = "gcl"

    def __init__(self, run: TrainedRun, variant: str, condition: int | None = None) -> None:
        self.run, self.variant, self.task = run, variant, run.task
        self.controllers = run.final if variant == "controller" else run.initial
        if variant == "global":
            self.dZ = run.global_policy.dZ
        else:
            self.dZ = next(iter(self.controllers.values())).dX
        if condition is not None and condition not in self.controllers and variant != "global":
            raise UserError(f"{run.path}: condition {condition}: not a trained condition "
                            f"(trained: {', '.join(map(str, sorted(self.controllers)))})")
        self.condition = condition
        self.config = _config(run, variant, self.dZ)
        self._starts: dict[int, np.ndarray] | None = None
        self.reset()

    @property
    def step(self) -> int:
        """select_action calls since the last ``reset()``."""
        return self._step

    def reset(self) -> None:
        """Start a new episode: the step count goes back to 0 and the rows choose their controllers anew."""
        self._step = 0
        self._rows: list[int] | None = None
        self._trackers: list[Any] | None = None

    def eval(self) -> RunPolicy:  # lerobot's loops call it on a torch policy; there is nothing to switch
        return self

    def _vector(self, batch: dict[str, Any], key: str) -> tuple[np.ndarray, Any]:
        """``batch[key]`` as (B, width) float64, and the value itself (for the output's device)."""
        value = batch[key]
        arr = value.detach().cpu().double().numpy() if hasattr(value, "detach") else np.asarray(value, float)
        width = self.config.input_features[key].shape[0]
        if arr.ndim == 1 and arr.shape[0] == width:  # one observation: a batch of one
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != width:
            raise UserError(f"select_action: batch: {key}: expected shape (B, {width}), got {tuple(arr.shape)}")
        if not np.all(np.isfinite(arr)):
            raise UserError(f"select_action: batch: {key}: contains NaN or inf")
        return arr, value

    def _observations(self, batch: dict[str, Any]) -> tuple[np.ndarray, Any]:
        """z (B, dZ) from the batch, and the state tensor (for the output's device)."""
        keys = list(self.config.input_features)
        images = [IMAGE_PREFIX + c for c in self.run.features.cameras] if self.run.features is not None else []
        for key in keys:
            if key not in batch and not (key == ENV_STATE_KEY and images and all(k in batch for k in images)):
                alt = f", or the camera images {', '.join(images)}" if key == ENV_STATE_KEY else ""
                raise UserError(f"select_action: batch: {key}: missing (the policy reads {', '.join(keys)}{alt})")
        state, like = self._vector(batch, STATE_KEY)
        parts = [state]
        if ENV_STATE_KEY in keys:
            parts.append(self._vector(batch, ENV_STATE_KEY)[0] if ENV_STATE_KEY in batch
                         else self._tracked([_frames(batch[k], k, self.run.features.image_size) for k in images]))
        if len({len(p) for p in parts}) != 1:
            raise UserError(f"select_action: batch: {', '.join(keys)}: different batch sizes")
        return np.concatenate(parts, axis=1), like

    def _tracked(self, frames: list[np.ndarray]) -> np.ndarray:
        """[points, velocities] (B, dF) of each row's camera frames, one tracker per row over the episode
        (the run's own encoder and Kalman filter, as on the robot)."""
        B = len(frames[0])
        if self._trackers is None:
            self._trackers = [self.run.features.tracker() for _ in range(B)]
            for tracker in self._trackers:
                tracker.reset()
        if len(self._trackers) != B or any(len(f) != B for f in frames):
            raise UserError(f"select_action: batch size {B} changed within the episode (was "
                            f"{len(self._trackers)}); call reset() first")
        out = []
        for b, tracker in enumerate(self._trackers):
            f, fdot = tracker(tuple(cam[b] for cam in frames) if len(frames) > 1 else frames[0][b])
            out.append(np.concatenate([np.asarray(f, dtype=np.float64), np.asarray(fdot, dtype=np.float64)]))
        return np.stack(out)

    def _controller_rows(self, Z: np.ndarray) -> list[int]:
        """The trained condition of each row, chosen at an episode's first step."""
        if self._rows is not None:
            if len(self._rows) != len(Z):
                raise UserError(f"select_action: batch size {len(Z)} changed within the episode (was "
                                f"{len(self._rows)}); call reset() first")
            return self._rows
        if self.condition is not None:
            self._rows = [self.condition] * len(Z)
            return self._rows
        if self._starts is None:
            task, run = self.task, self.run
            self._starts = {c: initial_state(task, task.condition(run.split, c), run.features)
                            for c in sorted(self.controllers)}
        self._rows = [nearest_condition(z, self._starts) for z in Z]
        return self._rows

    def select_action(self, batch: dict[str, Any]) -> Any:
        """The mean action of each row at the current step, (B, dU) float32 on the state's device (a
        single observation, (dX,), is a batch of one)."""
        import torch

        Z, like = self._observations(batch)
        t = min(self._step, self.task.horizon - 1)
        if self.variant == "global":
            U = self.run.global_policy.mean(Z, t)
        else:
            rows = self._controller_rows(Z)
            U = np.stack([self.controllers[c].mean_action(t, z) for c, z in zip(rows, Z, strict=True)])
        self._step += 1
        U = np.clip(U, self.task.action_low, self.task.action_high)
        device = like.device if hasattr(like, "device") else "cpu"
        return torch.as_tensor(U, dtype=torch.float32, device=device)

    __call__ = select_action


def _frames(value: Any, key: str, size: tuple[int, int]) -> np.ndarray:
    """Camera frames of a batch as uint8 (B, H, W, 3): lerobot's float (B, 3, H, W) in [0, 1] or uint8
    (B, H, W, 3), one frame without the batch axis; at the encoder's image size."""
    arr = value.detach().cpu().numpy() if hasattr(value, "detach") else np.asarray(value)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim == 4 and arr.shape[-1] != 3 and arr.shape[1] == 3:
        arr = arr.transpose(0, 2, 3, 1)
    if arr.ndim != 4 or arr.shape[1:] != (*size, 3):
        raise UserError(f"select_action: batch: {key}: expected frames of {size[0]}x{size[1]} RGB (the encoder's "
                        f"image size), got shape {tuple(np.shape(value))}")
    if np.issubdtype(arr.dtype, np.floating):
        arr = np.rint(np.clip(arr, 0.0, 1.0) * 255.0).astype(np.uint8)
    return np.ascontiguousarray(arr, dtype=np.uint8)


def load_policy(run_dir: Path | str, variant: str | None = None, condition: int | None = None) -> RunPolicy:
    """A ``train`` output as a lerobot-style policy. ``variant``: global, controller or initial (none:
    global where the run trained π_θ, else controller); ``condition``: pin the controller of that
    trained condition instead of choosing the nearest per row."""
    run = load_run(Path(run_dir))
    has_global = run.global_policy is not None
    if variant is None:
        variant = "global" if has_global else "controller"
    if variant not in POLICY_VARIANTS:
        raise UserError(f"{run_dir}: variant {variant!r}: not one of {', '.join(POLICY_VARIANTS)}")
    if variant == "global" and not has_global:
        raise UserError(f"{run_dir}: variant global: the run has no global policy (train with --global-policy)")
    if variant != "global" and not run.final:
        raise UserError(f"{run_dir}: variant {variant}: a {run.method} run has no local controllers (use global)")
    return RunPolicy(run, variant, condition)
