"""``reacher3``: a torque-controlled 3-link planar arm reaching a goal among obstacles (paper §6.1).

Plain MuJoCo (``assets/reacher3.xml``): three hinge joints in the horizontal plane, two
cylindrical obstacles the links collide with, a fixed goal. Conditions vary the initial arm
configuration. State x = (q₀, q₁, q₂, q̇₀, q̇₁, q̇₂, tip − goal (x, y)), dX = 8; action u =
joint torques (N·m), 20 Hz, T = 50. Metric: final distance of the tip to the goal.

The expert picks a collision-free inverse-kinematics solution (searching the redundant end-link
angle and both elbow branches, checking the min-jerk joint path against the obstacles with
MuJoCo's collision detection) and tracks it by computed torque.
"""

from __future__ import annotations

import mujoco
import numpy as np

from gcl.envs.base import Condition, Expert, angle_wrap, grid_conditions, uniform_box
from gcl.envs.mjc import ComputedTorqueExpert, MujocoTask, min_jerk
from gcl.errors import UserError

LINKS = (0.3, 0.25, 0.2)
W_DIST = 10.0
W_VEL = 0.01
W_U = 0.01
SUCCESS_RADIUS = 0.05
_TRAIN_Q0 = [(-0.6, 0.5, 0.3), (0.1, -1.0, -0.6), (-1.2, 1.2, 0.8), (2.6, 0.6, 0.4)]
_TEST_Q0 = [(-0.9, 0.4, 1.0), (0.0, -0.5, -1.2), (2.2, 1.0, 0.2), (-1.5, 0.9, -0.4)]
Q0_LOW, Q0_HIGH = (-1.5, -1.0, -1.2), (2.6, 1.2, 1.0)
GOAL_JITTER = 0.04


class Reacher3Task(MujocoTask):
    """The 3-link reaching benchmark (dX = 8, dU = 3)."""

    name = "reacher3"
    xml_name = "reacher3.xml"
    nq_arm = 3
    state_names = ("q0", "q1", "q2", "qd0", "qd1", "qd2", "tip_dx", "tip_dy")
    action_names = ("tau0", "tau1", "tau2")
    horizon = 50
    dt = 0.05
    cameras = ("top",)
    action_low = np.array([-4.0, -3.0, -2.0])
    action_high = np.array([4.0, 3.0, 2.0])
    demo_noise = 0.02
    reach_time = 1.6

    def __init__(self) -> None:
        super().__init__()
        self.goal = self.base_model.site("goal").pos[:2].copy()
        self._tip = self.base_model.site("tip").id
        # geom ids are the XML's, the same in every condition's model
        self._obstacles = frozenset(self.base_model.geom(f"obstacle{i}").id for i in range(2))

    def fixed_conditions(self, split: str) -> list[Condition]:
        q0s = _TRAIN_Q0 if split == "train" else _TEST_Q0
        return grid_conditions(self.name, split, [{"q0": q} for q in q0s])

    def draw_condition(self, rng: np.random.Generator) -> dict:
        """An initial configuration in the box the fixed ones span, and a target moved up to
        ``GOAL_JITTER`` from the fixed goal (the fixed conditions all use the fixed goal); a start
        touching an obstacle is left out (:meth:`admits`)."""
        goal = np.asarray(self.goal) + rng.uniform(-GOAL_JITTER, GOAL_JITTER, 2)
        return {"q0": uniform_box(rng, Q0_LOW, Q0_HIGH), "goal": tuple(round(float(g), 4) for g in goal)}

    def goal_of(self, condition: Condition) -> np.ndarray:
        """The condition's goal (x, y): its own ``goal``, else the model's fixed goal site."""
        goal = condition.params.get("goal")
        return self.goal if goal is None else np.asarray(goal, dtype=np.float64)

    def configure_model(self, model: mujoco.MjModel, condition: Condition) -> None:
        model.site_pos[model.site("goal").id, :2] = self.goal_of(condition)

    def initial_qpos(self, condition: Condition) -> np.ndarray:
        return np.asarray(condition.params["q0"], dtype=np.float64)

    def state(self, model: mujoco.MjModel, data: mujoco.MjData, condition: Condition) -> np.ndarray:
        tip = data.site_xpos[self._tip, :2] - self.goal_of(condition)
        return np.concatenate([data.qpos[:3], data.qvel[:3], tip])

    # -- ground truth ------------------------------------------------------------------------
    def true_cost(self, X: np.ndarray, U: np.ndarray, condition: Condition) -> np.ndarray:
        """c = 10 d² + 0.01 ‖q̇‖² + 0.01 ‖τ‖², d the tip-to-goal distance; (N, T)."""
        self._check_condition(condition)
        X = self._check_X(X)
        U = self._check_U(U, X)
        d2 = np.sum(X[..., 6:8] ** 2, -1)
        return W_DIST * d2 + W_VEL * np.sum(X[..., 3:6] ** 2, -1) + W_U * np.sum(U**2, -1)

    def final_distance(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        self._check_condition(condition)
        return np.linalg.norm(self._check_X(X)[:, -1, 6:8], axis=-1)

    def success(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        """The tip ends within 5 cm of the goal."""
        return self.final_distance(X, condition) < SUCCESS_RADIUS

    # -- expert ------------------------------------------------------------------------------
    def plan(self, condition: Condition) -> list[np.ndarray]:
        """Joint waypoints [q0, (via,) q_goal] of a collision-free path to the goal."""
        self._check_condition(condition)
        return self.cached_plan(condition, self._plan)

    def admits(self, condition: Condition) -> bool:
        """A draw is kept when its start pose clears the obstacles by the planner's margin: from a
        pose closer than that the expert has no path (every other draw it plans)."""
        model, data = self._clearance_model(condition)
        return self._pose_clear(model, data, self.initial_qpos(condition))

    def _clearance_model(self, condition: Condition) -> tuple[mujoco.MjModel, mujoco.MjData]:
        model = self.load_model(condition)
        model.geom_margin[:] = 0.03  # report near-contacts as contacts for the clearance test
        return model, mujoco.MjData(model)

    def _pose_clear(self, model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray) -> bool:
        data.qpos[:3] = q
        mujoco.mj_forward(model, data)
        return not any((c.geom1 in self._obstacles or c.geom2 in self._obstacles) and c.dist < 0.02
                       for c in data.contact[: data.ncon])

    def _path_clear(self, model: mujoco.MjModel, data: mujoco.MjData, path: list[np.ndarray]) -> bool:
        return all(self._pose_clear(model, data, min_jerk(a, b, s)[0])
                   for a, b in zip(path[:-1], path[1:]) for s in np.linspace(0.0, 1.0, 25))

    def _plan(self, condition: Condition) -> list[np.ndarray]:
        q0 = self.initial_qpos(condition)
        model, data = self._clearance_model(condition)
        candidates = []
        for phi in np.linspace(-np.pi, np.pi, 73):
            for q in ik_planar(self.goal_of(condition), phi):
                q = q0 + angle_wrap(q - q0)  # the nearest equivalent angles
                if np.all(np.abs(q[1:]) < 2.7):
                    candidates.append(q)
        candidates.sort(key=lambda q: float(np.sum((q - q0) ** 2)))
        # direct, else fold the arm (elbow and wrist bent, radius < the obstacles'), swing, unfold
        vias = [None] + [np.array([q0[0], e * f1, e * f2]) for f1, f2 in ((1.6, 1.2), (2.4, 1.2), (2.4, 2.0))
                         for e in (1.0, -1.0)]
        for via in vias:
            for q in candidates:
                path = [q0, q] if via is None else [q0, via, np.array([q[0], via[1], via[2]]), q]
                if self._path_clear(model, data, path):
                    return path
        raise UserError(f"task reacher3: condition {condition.name}: q0: no collision-free path to the goal")

    def expert(self, condition: Condition, rng: np.random.Generator, noise: float | None = None) -> Expert:
        """Computed-torque tracking of the planned collision-free min-jerk path."""
        path = self.plan(condition)
        seg = self.reach_time / (len(path) - 1)
        return ComputedTorqueExpert(self, condition, path, [seg] * (len(path) - 1), rng,
                                    self.demo_noise if noise is None else noise)



def ik_planar(goal: np.ndarray, phi: float) -> list[np.ndarray]:
    """Both elbow solutions of the 3-link planar IK with end-link heading ``phi``."""
    l0, l1, l2 = LINKS
    w = np.asarray(goal, dtype=np.float64) - l2 * np.array([np.cos(phi), np.sin(phi)])
    r2 = float(w @ w)
    c1 = (r2 - l0 * l0 - l1 * l1) / (2 * l0 * l1)
    if abs(c1) > 1.0:
        return []
    out = []
    for sign in (1.0, -1.0):
        q1 = sign * np.arccos(c1)
        q0 = np.arctan2(w[1], w[0]) - np.arctan2(l1 * np.sin(q1), l0 + l1 * np.cos(q1))
        out.append(np.array([q0, q1, phi - q0 - q1]))
    return out
