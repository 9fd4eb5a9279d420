"""gcl.envs: the tasks — the paper's simulated benchmarks (§6.1) and robosuite manipulation tasks.

Each task gives named states and actions, 4 train + 4 test conditions, a ground-truth cost, a
success test, camera rendering (OSMesa) where it has cameras, and an expert for demonstrations.
``get_task(name)`` builds one; robosuite is imported only by the tasks that use it.
"""

from __future__ import annotations

import importlib
from functools import lru_cache

from gcl.envs.base import Condition, Env, Expert, Rollout, Task, rollout
from gcl.errors import UserError

TASKS: tuple[str, ...] = ("nav2d", "reacher3", "peg7", "lift", "reach_visual")
_CLASSES = {
    "nav2d": ("gcl.envs.nav2d", "Nav2DTask"),
    "reacher3": ("gcl.envs.reacher3", "Reacher3Task"),
    "peg7": ("gcl.envs.peg7", "Peg7Task"),
    "lift": ("gcl.envs.lift", "LiftTask"),
    "reach_visual": ("gcl.envs.reach_visual", "ReachVisualTask"),
}


@lru_cache(maxsize=None)
def get_task(name: str) -> Task:
    """The task called ``name`` (one of :data:`TASKS`); one shared instance per name."""
    if name not in _CLASSES:
        raise UserError(f"task: {name!r} is not one of {', '.join(TASKS)}")
    module, cls = _CLASSES[name]
    return getattr(importlib.import_module(module), cls)()


__all__ = ["TASKS", "Condition", "Env", "Expert", "Rollout", "Task", "get_task", "rollout"]
