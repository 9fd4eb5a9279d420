"""``lift``: robosuite's ``Lift`` with the Panda under OSC_POSE, fixed cube placement per condition.

State x = gripper position (3) and velocity (3), finger joints (2), cube position (3), dX = 11;
action u = OSC_POSE deltas (dx, dy, dz, droll, dpitch, dyaw) ∈ [−1, 1]⁶ and the gripper command
(−1 open, +1 close), dU = 7; 20 Hz, T = 50; camera ``agentview``. Each condition places the cube
at a fixed (x, y, yaw) after robosuite's reset (robosuite's global-RNG draws are undone, so the
caller's ``np.random`` state is untouched). Success is robosuite's: cube 4 cm above the table.
The expert is scripted: above the cube, down, close, lift.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gcl.envs.base import Condition, Expert, grid_conditions, uniform_box
from gcl.envs.robosuite_common import TABLE_TOP, RobosuiteEnv, RobosuiteTask

CUBE_HALF = 0.021
LIFT_SUCCESS = 0.04
LIFT_GOAL = 0.10
W_REACH, W_LIFT, W_U = 10.0, 100.0, 0.01
_TRAIN_CUBES = [(0.0, 0.0, 0.0), (0.05, -0.06, 0.4), (-0.04, 0.07, -0.3), (0.06, 0.05, 0.8)]
_TEST_CUBES = [(-0.05, -0.05, 0.2), (0.03, 0.08, -0.6), (0.07, -0.02, 1.2), (-0.06, 0.02, 0.5)]
CUBE_LOW, CUBE_HIGH = (-0.06, -0.06, -0.6), (0.07, 0.08, 1.2)


class LiftTask(RobosuiteTask):
    """Panda cube lift (dX = 11, dU = 7)."""

    name = "lift"
    state_names = ("eef_x", "eef_y", "eef_z", "eef_vx", "eef_vy", "eef_vz", "finger_l", "finger_r",
                   "cube_x", "cube_y", "cube_z")
    action_names = ("osc_dx", "osc_dy", "osc_dz", "osc_droll", "osc_dpitch", "osc_dyaw", "gripper")
    horizon = 50
    dt = 0.05
    cameras = ("agentview",)
    action_low = -np.ones(7)
    action_high = np.ones(7)
    demo_noise = 0.03

    def robosuite_env(self) -> tuple[Any, str, dict[str, Any]]:
        return "Lift", "OSC_POSE", {"use_object_obs": False}

    def fixed_conditions(self, split: str) -> list[Condition]:
        cubes = _TRAIN_CUBES if split == "train" else _TEST_CUBES
        return grid_conditions(self.name, split, [{"cube": c} for c in cubes])

    def draw_condition(self, rng: np.random.Generator) -> dict:
        """A cube pose (x, y offset on the table, yaw) in the range the fixed poses come from."""
        return {"cube": uniform_box(rng, CUBE_LOW, CUBE_HIGH)}

    def make_env(self, condition: Condition) -> "LiftEnv":
        self._check_condition(condition)
        return LiftEnv(self, condition)

    # -- ground truth ------------------------------------------------------------------------
    def true_cost(self, X: np.ndarray, U: np.ndarray, condition: Condition) -> np.ndarray:
        """c = 10 ‖eef − cube‖² + 100 (z_goal − z_cube)₊² + 0.01 ‖u‖², z_goal 10 cm up; (N, T)."""
        self._check_condition(condition)
        X = self._check_X(X)
        U = self._check_U(U, X)
        reach = np.sum((X[..., 0:3] - X[..., 8:11]) ** 2, -1)
        short = np.maximum(0.0, TABLE_TOP + CUBE_HALF + LIFT_GOAL - X[..., 10])
        return W_REACH * reach + W_LIFT * short**2 + W_U * np.sum(U**2, -1)

    def final_distance(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        """How far (m) the cube's centre is below the success height at the end (0 once lifted)."""
        self._check_condition(condition)
        z = self._check_X(X)[:, -1, 10]
        return np.maximum(0.0, TABLE_TOP + LIFT_SUCCESS - z)

    def success(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        """robosuite's Lift test: the cube's centre ends more than 4 cm above the table top."""
        self._check_condition(condition)
        return self._check_X(X)[:, -1, 10] > TABLE_TOP + LIFT_SUCCESS

    def expert(self, condition: Condition, rng: np.random.Generator, noise: float | None = None) -> Expert:
        """Scripted grasp: approach above the cube, descend, close, lift (phases by time step)."""
        self._check_condition(condition)
        return _ScriptedLift(self, rng, self.demo_noise if noise is None else noise)


class _ScriptedLift(Expert):
    APPROACH, DESCEND, CLOSE = 16, 30, 38
    GAIN = 1.0 / 0.05 * 0.6  # OSC input 1 = 5 cm

    def act(self, t: int, x: np.ndarray) -> np.ndarray:
        eef, cube = x[0:3], x[8:11]
        if t < self.APPROACH:
            target, grip = cube + [0.0, 0.0, 0.10], -1.0
        elif t < self.DESCEND:
            target, grip = cube + [0.0, 0.0, -0.005], -1.0
        elif t < self.CLOSE:
            target, grip = eef.copy(), 1.0
        else:
            target, grip = np.array([cube[0], cube[1], TABLE_TOP + 0.25]), 1.0
        u = np.zeros(7)
        u[:3] = np.clip(self.GAIN * (target - eef), -1.0, 1.0)
        u[6] = grip
        return u

    def __call__(self, t: int, x: np.ndarray, frame: np.ndarray | None = None) -> np.ndarray:
        u = super().__call__(t, x, frame)
        u[6] = self.act(t, np.asarray(x, dtype=np.float64))[6]  # the gripper command stays binary
        return u


class LiftEnv(RobosuiteEnv):
    """One episode of lift: the cube set at the condition's pose after robosuite's reset."""

    def _state(self) -> np.ndarray:
        d = self.sim.env.sim.data
        fingers = np.array([d.qpos[i] for i in self.sim.env.robots[0]._ref_gripper_joint_pos_indexes["right"]])
        cube = np.array(d.body_xpos[self.sim.env.cube_body_id])
        return np.concatenate([self.sim.eef_pos(), self.sim.eef_vel(), fingers, cube])

    def _place(self) -> None:
        x, y, yaw = self.condition.params["cube"]
        quat = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        sim = self.sim.env.sim
        half = float(self.sim.env.cube.size[2])
        sim.data.set_joint_qpos(self.sim.env.cube.joints[0], np.array([x, y, TABLE_TOP + half, *quat]))
        sim.forward()
