"""``peg7``: 3-D peg insertion with a torque-controlled 7-DoF arm at 20 Hz (paper §6.1).

Plain MuJoCo (``assets/peg7.xml``): the peg is welded to the last link; the block with the
0.1 m deep square hole moves per condition. State x = (q (7), q̇ (7), peg tip − its target (3),
peg top − its target (3)), dX = 20, as the end-effector points of the GPS peg experiments; action
u = joint torques. True cost (paper §6.1): w d² + v log(d² + α), d² the summed squared
distances of the two peg tips to their targets (the tip at the hole bottom, the top 0.1 m above
it). Success: the peg reaches the bottom of the hole.

The expert solves damped-least-squares IK for the two peg points above the hole and along the
insertion line, and tracks the min-jerk joint path by computed torque.
"""

from __future__ import annotations

import mujoco
import numpy as np

from gcl.envs.base import Condition, Expert, grid_conditions, peg_cost, uniform_box
from gcl.envs.mjc import ComputedTorqueExpert, MujocoTask
from gcl.errors import UserError

HOLE_DEPTH = 0.1
PEG_LENGTH = 0.1
HOLE_HALF_WIDTH = 0.022
W_D2, V_LOG, ALPHA = 10.0, 1.0, 1e-5
W_U = 1e-4
START_TIP = (0.3, 0.0, 0.22)
_TRAIN_HOLES = [(0.45, 0.0), (0.40, 0.10), (0.50, -0.08), (0.42, -0.12)]
_TEST_HOLES = [(0.48, 0.06), (0.38, -0.05), (0.44, 0.12), (0.52, 0.02)]
HOLE_LOW, HOLE_HIGH = (0.38, -0.12), (0.52, 0.12)


class Peg7Task(MujocoTask):
    """The 7-DoF peg insertion benchmark (dX = 20, dU = 7)."""

    name = "peg7"
    xml_name = "peg7.xml"
    nq_arm = 7
    state_names = tuple(f"q{i}" for i in range(7)) + tuple(f"qd{i}" for i in range(7)) + (
        "tip_dx", "tip_dy", "tip_dz", "top_dx", "top_dy", "top_dz")
    action_names = tuple(f"tau{i}" for i in range(7))
    horizon = 60
    dt = 0.05
    cameras = ("side",)
    action_low = np.array([-30.0, -30.0, -15.0, -15.0, -6.0, -6.0, -3.0])
    action_high = -action_low
    demo_noise = 0.005
    move_time, insert_time = 1.3, 1.0

    def __init__(self) -> None:
        super().__init__()
        model = self.base_model
        self._tip, self._top = model.site("peg_tip").id, model.site("peg_top").id
        self._hole = model.body("hole").id
        self._q0: np.ndarray | None = None

    # -- conditions --------------------------------------------------------------------------
    def fixed_conditions(self, split: str) -> list[Condition]:
        holes = _TRAIN_HOLES if split == "train" else _TEST_HOLES
        return grid_conditions(self.name, split, [{"hole": h} for h in holes])

    def draw_condition(self, rng: np.random.Generator) -> dict:
        """A hole position in the patch the fixed holes come from."""
        return {"hole": uniform_box(rng, HOLE_LOW, HOLE_HIGH)}

    def targets(self, condition: Condition) -> tuple[np.ndarray, np.ndarray]:
        """World targets of the peg tip (hole bottom) and the peg top (0.1 m above it)."""
        self._check_condition(condition)
        hx, hy = condition.params["hole"]
        return np.array([hx, hy, -HOLE_DEPTH]), np.array([hx, hy, PEG_LENGTH - HOLE_DEPTH])

    def configure_model(self, model: mujoco.MjModel, condition: Condition) -> None:
        model.body_pos[self._hole, :2] = condition.params["hole"]

    def initial_qpos(self, condition: Condition) -> np.ndarray:
        """The same start for every condition: peg vertical above ``START_TIP``."""
        if self._q0 is None:
            model = self.load_model(condition)
            tip = np.asarray(START_TIP)
            self._q0 = solve_ik(model, self._tip, self._top, tip, tip + [0, 0, PEG_LENGTH], _NOMINAL)
        return self._q0.copy()

    def state(self, model: mujoco.MjModel, data: mujoco.MjData, condition: Condition) -> np.ndarray:
        tip_t, top_t = self.targets(condition)
        return np.concatenate([data.qpos[:7], data.qvel[:7], data.site_xpos[self._tip] - tip_t,
                               data.site_xpos[self._top] - top_t])

    # -- ground truth ------------------------------------------------------------------------
    def true_cost(self, X: np.ndarray, U: np.ndarray, condition: Condition) -> np.ndarray:
        """c = w d² + v log(d² + α) + w_u ‖τ‖² (paper §6.1), d² over both peg points; (N, T)."""
        self._check_condition(condition)
        X = self._check_X(X)
        U = self._check_U(U, X)
        d2 = np.sum(X[..., 14:20] ** 2, -1)
        return peg_cost(d2, W_D2, V_LOG, ALPHA) + W_U * np.sum(U**2, -1)

    def final_distance(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        """Distance of the peg tip to the hole bottom at the end (paper Fig. 2, depth 0.1 m)."""
        self._check_condition(condition)
        return np.linalg.norm(self._check_X(X)[:, -1, 14:17], axis=-1)

    def success(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        """The peg tip ends at the bottom of the hole: within 1 cm of its depth, inside the opening."""
        self._check_condition(condition)
        tip = self._check_X(X)[:, -1, 14:17]
        return (np.abs(tip[:, 2]) < 0.01) & np.all(np.abs(tip[:, :2]) < HOLE_HALF_WIDTH, axis=-1)

    # -- expert ------------------------------------------------------------------------------
    def plan(self, condition: Condition) -> list[np.ndarray]:
        """Joint waypoints: start, above the hole, then 4 points down the insertion line."""
        self._check_condition(condition)
        return self.cached_plan(condition, self._plan)

    def _plan(self, condition: Condition) -> list[np.ndarray]:
        model = self.load_model(condition)
        tip_t, _ = self.targets(condition)
        q = self.initial_qpos(condition)
        path = [q]
        for depth in (-0.05, 0.0, HOLE_DEPTH / 3, 2 * HOLE_DEPTH / 3, HOLE_DEPTH):
            tip = tip_t + [0.0, 0.0, HOLE_DEPTH - depth]
            q = solve_ik(model, self._tip, self._top, tip, tip + [0, 0, PEG_LENGTH], q)
            path.append(q)
        return path

    def expert(self, condition: Condition, rng: np.random.Generator, noise: float | None = None) -> Expert:
        """Computed-torque tracking: move above the hole, then straight down to the bottom."""
        path = self.plan(condition)
        n_in = len(path) - 2
        durations = [self.move_time] + [self.insert_time / n_in] * n_in
        return ComputedTorqueExpert(self, condition, path, durations, rng,
                                    self.demo_noise if noise is None else noise, kp=150.0, kd=25.0)


_NOMINAL = np.array([0.0, 0.4, 0.0, 1.2, 0.0, 1.5, 0.0])



def solve_ik(model: mujoco.MjModel, tip_site: int, top_site: int, tip: np.ndarray, top: np.ndarray,
             q_init: np.ndarray, iterations: int = 500, damping: float = 1e-4) -> np.ndarray:
    """Damped least squares IK placing two sites (the peg's tip and top) at world points.

    Δq = Jᵀ (J Jᵀ + λ I)⁻¹ e on the stacked 6×7 Jacobian, plus a null-space pull to ``q_init``
    (the redundant DoF); joints clipped to their ranges.
    """
    data = mujoco.MjData(model)
    q = np.asarray(q_init, dtype=np.float64).copy()
    lo, hi = model.jnt_range[:7, 0], model.jnt_range[:7, 1]
    jp_tip, jp_top = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    err = np.inf
    for _ in range(iterations):
        data.qpos[:7] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        e = np.concatenate([tip - data.site_xpos[tip_site], top - data.site_xpos[top_site]])
        err = float(np.linalg.norm(e))
        if err < 1e-5:
            break
        mujoco.mj_jacSite(model, data, jp_tip, None, tip_site)
        mujoco.mj_jacSite(model, data, jp_top, None, top_site)
        J = np.vstack([jp_tip[:, :7], jp_top[:, :7]])
        JJ = J @ J.T + damping * np.eye(6)
        dq = J.T @ np.linalg.solve(JJ, e)
        null = np.eye(7) - J.T @ np.linalg.solve(JJ, J)
        dq += 0.02 * null @ (q_init - q)
        q = np.clip(q + dq, lo, hi)
    if err > 1e-3:
        raise UserError(f"task peg7: ik: target {np.round(tip, 3).tolist()} unreachable (error {err:.3g} m)")
    return q
