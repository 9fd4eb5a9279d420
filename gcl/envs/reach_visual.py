"""``reach_visual``: bring the Panda's gripper over a target seen only in the camera (robosuite).

In the spirit of the paper's pouring task (§6.2): the target's position changes per condition
and is NOT in the state vector — a flat red disk on the table, visual only (no collision) —
so a learned cost can succeed only through feature points of the camera image (Finn et al. 2016).

State x = gripper position (3) and linear velocity (3); action u = OSC_POSITION deltas in
[−1, 1]³ (±5 cm per step); 20 Hz, T = 40; the gripper stays closed. The goal point is
``HOVER`` above the disk centre; success: within ``SUCCESS_RADIUS`` of it at the end. The
expert follows the target with the operational-space controller (a clipped P–D law).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np

from gcl.envs.base import Condition, Expert, Task, grid_conditions, uniform_box
from gcl.envs.robosuite_common import TABLE_TOP, RobosuiteEnv, RobosuiteTask, import_robosuite

HOVER = 0.06
MARKER_RADIUS = 0.07  # 7 cm: about 2 px of the 16x16 decoder target at 64x64, large enough for the loss to see
MARKER_RGBA = "0.9 0.1 0.1 1"
SUCCESS_RADIUS = 0.05
W_DIST = 100.0
W_VEL = 1.0
W_U = 0.1
CAMERA = "reachview"
# a fixed camera in front of the table, above it, looking at the workspace: it sees the disk at
# every target and the gripper from its start pose on (agentview cuts the start pose off)
CAMERA_POS = (0.75, 0.0, 1.40)
CAMERA_LOOKAT = (-0.02, 0.0, 0.88)
_TRAIN_TARGETS = [(0.10, 0.15), (-0.05, -0.15), (0.15, -0.05), (0.0, 0.05)]
_TEST_TARGETS = [(0.05, -0.10), (0.12, 0.10), (-0.05, 0.15), (0.08, 0.0)]
TARGET_LOW, TARGET_HIGH = (-0.05, -0.15), (0.15, 0.15)


def look_at_quat(pos: tuple[float, ...], target: tuple[float, ...]) -> np.ndarray:
    """(w, x, y, z) orientation of a MuJoCo camera at ``pos`` looking at ``target``, z up."""
    z = np.asarray(pos, dtype=np.float64) - np.asarray(target, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.stack([x, y, z], axis=1).reshape(-1))
    return quat


@lru_cache(maxsize=1)
def _env_class() -> type:
    """The robosuite environment class, defined on first use (robosuite is imported lazily)."""
    import_robosuite()
    from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
    from robosuite.models.arenas import TableArena
    from robosuite.models.tasks import ManipulationTask

    class GclReachVisual(ManipulationEnv):
        """Table, Panda and a visual-only target disk whose position is set per episode."""

        def __init__(self, **kwargs: Any):
            self.table_full_size = (0.8, 0.8, 0.05)
            self.table_offset = np.array((0.0, 0.0, TABLE_TOP))
            super().__init__(**kwargs)

        def _load_model(self) -> None:
            super()._load_model()
            robot = self.robots[0].robot_model
            robot.set_base_xpos(robot.base_xpos_offset["table"](self.table_full_size[0]))
            arena = TableArena(table_full_size=self.table_full_size, table_offset=self.table_offset)
            arena.set_origin([0, 0, 0])
            arena.set_camera(CAMERA, pos=list(CAMERA_POS), quat=list(look_at_quat(CAMERA_POS, CAMERA_LOOKAT)),
                             camera_attribs={"fovy": "45"})
            body = ET.SubElement(arena.worldbody, "body", name="gcl_target", pos=f"0 0 {TABLE_TOP + 0.001}")
            ET.SubElement(body, "geom", name="gcl_target_disk", type="cylinder",
                          size=f"{MARKER_RADIUS} 0.001", rgba=MARKER_RGBA, contype="0",
                          conaffinity="0", group="2", mass="0.001")
            self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot])

        def _setup_references(self) -> None:
            super()._setup_references()
            self.target_body_id = self.sim.model.body_name2id("gcl_target")

        def set_target(self, xy: np.ndarray) -> None:
            self.sim.model.body_pos[self.target_body_id][:2] = xy
            self.sim.forward()

        def reward(self, action: Any = None) -> float:
            return 0.0

        def _check_success(self) -> bool:
            return False

    return GclReachVisual


class ReachVisualTask(RobosuiteTask):
    """Panda reach to a camera-only target (dX = 6, dU = 3)."""

    name = "reach_visual"
    state_names = ("eef_x", "eef_y", "eef_z", "eef_vx", "eef_vy", "eef_vz")
    action_names = ("osc_dx", "osc_dy", "osc_dz")
    horizon = 40
    dt = 0.05
    cameras = (CAMERA, "agentview")
    action_low = -np.ones(3)
    action_high = np.ones(3)
    demo_noise = 0.05
    gripper_action = 1.0

    def robosuite_env(self) -> tuple[Any, str, dict[str, Any]]:
        return _env_class(), "OSC_POSITION", {}

    def fixed_conditions(self, split: str) -> list[Condition]:
        targets = _TRAIN_TARGETS if split == "train" else _TEST_TARGETS
        return grid_conditions(self.name, split, [{"target": t} for t in targets])

    def draw_condition(self, rng: np.random.Generator) -> dict:
        """A target position in the patch of the table the fixed targets come from."""
        return {"target": uniform_box(rng, TARGET_LOW, TARGET_HIGH)}

    def goal(self, condition: Condition) -> np.ndarray:
        """The point the gripper must reach: ``HOVER`` above the disk centre (world frame)."""
        self._check_condition(condition)
        x, y = condition.params["target"]
        return np.array([x, y, TABLE_TOP + HOVER])

    def make_env(self, condition: Condition) -> "ReachVisualEnv":
        self._check_condition(condition)
        return ReachVisualEnv(self, condition)

    def _distance(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        return np.linalg.norm(self._check_X(X)[..., :3] - self.goal(condition), axis=-1)

    def true_cost(self, X: np.ndarray, U: np.ndarray, condition: Condition) -> np.ndarray:
        """c = 100 d² + ‖v‖² + 0.1 ‖u‖², d the distance of the gripper to the goal point; (N, T)."""
        X = self._check_X(X)
        U = self._check_U(U, X)
        d = self._distance(X, condition)
        return W_DIST * d**2 + W_VEL * np.sum(X[..., 3:] ** 2, -1) + W_U * np.sum(U**2, -1)

    def final_distance(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        return self._distance(X, condition)[:, -1]

    def success(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        """Within 5 cm of the goal point at the last step."""
        return self.final_distance(X, condition) < SUCCESS_RADIUS

    def expert(self, condition: Condition, rng: np.random.Generator, noise: float | None = None) -> Expert:
        """Operational-space target following: u = clip(k_p (g − p) − k_d v)."""
        return _TargetFollower(self, self.goal(condition), rng, self.demo_noise if noise is None else noise)


class _TargetFollower(Expert):
    KP = 12.0
    KD = 1.0

    def __init__(self, task: Task, goal: np.ndarray, rng: np.random.Generator | None, noise_std: float):
        super().__init__(task, rng, noise_std)
        self.goal = goal

    def act(self, t: int, x: np.ndarray) -> np.ndarray:
        return np.clip(self.KP * (self.goal - x[:3]) - self.KD * x[3:], -1.0, 1.0)


class ReachVisualEnv(RobosuiteEnv):
    """One episode of reach_visual: the disk moved to the condition's target, the gripper held closed."""

    def _state(self) -> np.ndarray:
        return np.concatenate([self.sim.eef_pos(), self.sim.eef_vel()])

    def _place(self) -> None:
        self.sim.env.set_target(np.asarray(self.condition.params["target"], dtype=np.float64))

    def _controller_action(self, u: np.ndarray) -> np.ndarray:
        return np.concatenate([u, [self.task.gripper_action]])
