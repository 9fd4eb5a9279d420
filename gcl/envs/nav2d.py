"""``nav2d``: a force-controlled point mass navigating around obstacles to a goal (paper §6.1).

Modelled on the navigation task of Levine & Koltun (2012): linear, second-order dynamics and a
cost with several basins — a quadratic goal term plus Gaussian obstacle bumps — so a straight
line is expensive and the demonstrations pass through the gaps. Conditions vary the start.
Metric: the true cost. The expert is iLQR on the known model (:mod:`gcl.envs.ilqr`).

State x = (px, py, vx, vy), action u = (fx, fy) in newtons, dt = 0.05 s, T = 60.
Dynamics (semi-implicit Euler, mass m, viscous damping b):
v' = v + dt (u − b v) / m,  p' = p + dt v'.
"""

from __future__ import annotations

import numpy as np

from gcl.envs.base import Condition, Expert, Task, gaussian_bump, grid_conditions, uniform_box
from gcl.envs.ilqr import ILQRSolution, ilqr
from gcl.errors import UserError

GOAL = np.array([1.0, 0.0])
# obstacle centres, heights and radii: a column of three bumps between the starts and the goal
OBSTACLES = np.array([[0.0, 0.0], [0.0, 0.65], [0.0, -0.65]])
OBSTACLE_HEIGHT = 4.0
OBSTACLE_RADIUS = 0.2
W_GOAL = 1.0
W_VEL = 0.05
W_U = 0.05
MASS = 1.0
DAMPING = 0.5
SUCCESS_RADIUS = 0.1
_TRAIN_STARTS = [(-1.0, -0.5), (-1.0, 0.15), (-1.1, 0.55), (-0.9, -0.15)]
_TEST_STARTS = [(-1.0, 0.35), (-1.05, -0.35), (-0.95, 0.8), (-1.1, -0.8)]
START_LOW, START_HIGH = (-1.1, -0.8), (-0.9, 0.8)


class Nav2DTask(Task):
    """The 2-D navigation benchmark (dX = 4, dU = 2)."""

    name = "nav2d"
    state_names = ("px", "py", "vx", "vy")
    action_names = ("fx", "fy")
    horizon = 60
    dt = 0.05
    cameras = ()
    action_low = np.array([-10.0, -10.0])
    action_high = np.array([10.0, 10.0])
    demo_noise = 0.03

    def __init__(self) -> None:
        a = 1.0 - self.dt * DAMPING / MASS
        # x' = A x + B u
        self.A = np.array([[1, 0, self.dt * a, 0], [0, 1, 0, self.dt * a], [0, 0, a, 0], [0, 0, 0, a]], dtype=np.float64)
        c = self.dt / MASS
        self.B = np.array([[self.dt * c, 0], [0, self.dt * c], [c, 0], [0, c]], dtype=np.float64)
        self.goal = GOAL.copy()
        self.obstacles = OBSTACLES.copy()

    # -- conditions and simulation ---------------------------------------------------------
    def fixed_conditions(self, split: str) -> list[Condition]:
        starts = _TRAIN_STARTS if split == "train" else _TEST_STARTS
        return grid_conditions(self.name, split, [{"start": s} for s in starts])

    def draw_condition(self, rng: np.random.Generator) -> dict:
        """A start in the band the fixed starts come from, left of the obstacle column."""
        return {"start": uniform_box(rng, START_LOW, START_HIGH)}

    def initial_state(self, condition: Condition) -> np.ndarray:
        """x0 = (start, 0, 0) for the condition."""
        self._check_condition(condition)
        px, py = condition.params["start"]
        return np.array([px, py, 0.0, 0.0])

    def dynamics(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Batched linear dynamics x' = A x + B clip(u): X (N, 4), U (N, 2) → (N, 4)."""
        U = np.clip(U, self.action_low, self.action_high)
        return X @ self.A.T + U @ self.B.T

    def make_env(self, condition: Condition) -> "Nav2DEnv":
        return Nav2DEnv(self, condition)

    # -- ground truth ------------------------------------------------------------------------
    def _terms(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Goal term ‖p − g‖² and the obstacle bumps Σ_k h exp(−‖p − o_k‖²/2r²), shape (N, T)."""
        P = X[..., :2]
        goal = W_GOAL * np.sum((P - self.goal) ** 2, axis=-1)
        d2 = np.sum((P[..., None, :] - self.obstacles) ** 2, axis=-1)
        bumps = gaussian_bump(d2, OBSTACLE_HEIGHT, OBSTACLE_RADIUS).sum(axis=-1)
        return goal, bumps

    def true_cost(self, X: np.ndarray, U: np.ndarray, condition: Condition) -> np.ndarray:
        """c(x, u) = ‖p − g‖² + Σ_k h e^{−‖p−o_k‖²/2r²} + w_v‖v‖² + w_u‖u‖², shape (N, T)."""
        self._check_condition(condition)
        X = self._check_X(X)
        U = self._check_U(U, X)
        goal, bumps = self._terms(X)
        return goal + bumps + W_VEL * np.sum(X[..., 2:] ** 2, axis=-1) + W_U * np.sum(U**2, axis=-1)

    def final_distance(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        self._check_condition(condition)
        X = self._check_X(X)
        return np.linalg.norm(X[:, -1, :2] - self.goal, axis=-1)

    def min_clearance(self, X: np.ndarray) -> np.ndarray:
        """Smallest distance of the path to any obstacle centre, (N,)."""
        X = self._check_X(X)
        d = np.linalg.norm(X[..., None, :2] - self.obstacles, axis=-1)
        return d.min(axis=(1, 2))

    def success(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        """Ends within 0.1 m of the goal and never enters an obstacle's core (half its radius)."""
        return (self.final_distance(X, condition) < SUCCESS_RADIUS) & (self.min_clearance(X) > 0.5 * OBSTACLE_RADIUS)

    # -- expert ------------------------------------------------------------------------------
    def _derivs(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, ...]:
        T = X.shape[0]
        P = X[:, :2]
        diff = P[:, None, :] - self.obstacles  # (T, K, 2)
        b = gaussian_bump(np.sum(diff**2, -1), OBSTACLE_HEIGHT, OBSTACLE_RADIUS)  # (T, K)
        r2 = OBSTACLE_RADIUS**2
        lx = np.zeros((T, 4))
        lxx = np.zeros((T, 4, 4))
        lx[:, :2] = 2 * W_GOAL * (P - self.goal) - np.einsum("tk,tkd->td", b, diff) / r2
        lx[:, 2:] = 2 * W_VEL * X[:, 2:]
        hess_b = np.einsum("tk,tkd,tke->tde", b, diff, diff) / r2**2 - b.sum(-1)[:, None, None] * np.eye(2) / r2
        lxx[:, :2, :2] = 2 * W_GOAL * np.eye(2) + hess_b
        lxx[:, 2:, 2:] = 2 * W_VEL * np.eye(2)
        lu = 2 * W_U * U
        luu = np.broadcast_to(2 * W_U * np.eye(2), (T, 2, 2)).copy()
        lux = np.zeros((T, 2, 4))
        return lx, lu, lxx, luu, lux

    def plan(self, condition: Condition) -> ILQRSolution:
        """iLQR on the true cost from several initial guesses (straight, above, below); the best."""
        return self.cached_plan(condition, self._plan)

    def _plan(self, condition: Condition) -> ILQRSolution:
        x0 = self.initial_state(condition)
        T = self.horizon
        cost = lambda X, U: self.true_cost(X, U, condition)  # noqa: E731
        best: ILQRSolution | None = None
        for lateral in (0.0, 2.5, -2.5, 5.0, -5.0):
            U0 = np.zeros((T, 2))
            U0[: T // 3, 1] = lateral
            U0[: T // 3, 0] = 2.0
            sol = ilqr(x0, U0, self.dynamics, self.A, self.B, cost, self._derivs,
                       self.action_low, self.action_high, iterations=80)
            if best is None or sol.cost < best.cost:
                best = sol
        assert best is not None
        return best

    def expert(self, condition: Condition, rng: np.random.Generator, noise: float | None = None) -> Expert:
        """iLQR feedback controller u = ū_t + K_t (x − x̄_t) with Gaussian action noise from ``rng``."""
        self._check_condition(condition)
        return _PlanExpert(self, self.plan(condition), rng, self.demo_noise if noise is None else noise)



class _PlanExpert(Expert):
    def __init__(self, task: Task, plan: ILQRSolution, rng: np.random.Generator | None, noise_std: float):
        super().__init__(task, rng, noise_std)
        self.solution = plan

    def act(self, t: int, x: np.ndarray) -> np.ndarray:
        return self.solution.action(t, x)


class Nav2DEnv:
    """One nav2d episode: numpy linear dynamics, no cameras."""

    def __init__(self, task: Nav2DTask, condition: Condition):
        self.task = task
        self.condition = condition
        self.x = task.initial_state(condition)

    def reset(self) -> np.ndarray:
        self.x = self.task.initial_state(self.condition)
        return self.x.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        u = self.task.check_action(u)
        self.x = self.task.dynamics(self.x[None], u[None])[0]
        return self.x.copy()

    def render(self, camera: str, height: int, width: int) -> np.ndarray:
        raise UserError(f"task nav2d: camera: {camera!r}: this task has no cameras")

    def close(self) -> None:
        return None
