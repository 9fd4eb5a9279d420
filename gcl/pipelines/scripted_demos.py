"""Scripted experts on robosuite 1.5 and the robomimic-schema demo files they make.

:func:`make_demos` runs an expert in ``robosuite.make(env_name, **env_kwargs)`` and returns each
successful episode as a :class:`gcl.pipelines.robomimic_export.Demo` in robomimic's schema, as
robomimic's ``dataset_states_to_obs.py`` writes it through its ``EnvRobosuite`` wrapper:

- ``obs``/``next_obs``: the wrapper's view (:func:`robomimic_observation`: ``object`` for
  ``object-state``, every ``robot0_*`` key but ``robot0_proprio-state``, its ``joint_pos`` and
  ``eef_vel`` observables switched on), the observation of step t the one before action t;
- ``states``: ``env.sim.get_state().flatten()`` before each action; ``model_file``: the model XML
  right after reset, reloaded as robosuite's DataCollectionWrapper does, so that it and
  ``states[0]`` give the demo back exactly;
- ``rewards``: robosuite's reward of each action (sparse in :func:`stack_env_kwargs`: 1 on
  success); ``dones``: robomimic's done_mode 2, 1 where the task succeeds and at the last step.

robosuite places the objects itself (its placement sampler and the robot's initialization noise),
numpy's global RNG seeded before every reset from the seed and the attempt number
(``SeedSequence([seed, attempt])``, attempt 0 before ``robosuite.make``) and restored afterwards.
:class:`ScriptedStack` stacks Stack's cubeA on cubeB; :func:`write_stack_file` writes such a file.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcl.pipelines.robomimic_export import Demo, robomimic_env_args, robomimic_observation, write_robomimic

GAIN = 1.0 / 0.05 * 0.6  # OSC_POSE input 1 = 5 cm per step; 0.6 of the error per step
TURN_GAIN = 1.0 / 0.5 * 0.6  # its rotation input 1 = 0.5 rad per step
Expert = Callable[[Mapping[str, np.ndarray]], np.ndarray]


def quat_matrix(quat: Any) -> np.ndarray:
    """The rotation matrix of robosuite's (x, y, z, w) quaternion."""
    x, y, z, w = np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def rotation_vector(rot: np.ndarray) -> np.ndarray:
    """The axis-angle vector of a rotation matrix (angles below pi)."""
    angle = np.arccos(np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0))
    if angle < 1e-9:
        return np.zeros(3)
    axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    return axis / (2.0 * np.sin(angle)) * angle


def downward_hand(yaw: float) -> np.ndarray:
    """The hand's orientation pointing down (its z axis along -z), fingers closing along ``yaw``."""
    y = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([np.cross(y, z), y, z])


def grasp_yaw(cube_quat: Any, away: np.ndarray, hand_quat: Any) -> float:
    """The fingers' closing direction: along a side of the cube, the one more across ``away`` (the
    direction to an obstacle) so that no finger comes down on it, turned the shorter way from the
    hand's ``hand_quat``."""
    edge = quat_matrix(cube_quat)[:2, 0]
    base = float(np.arctan2(edge[1], edge[0]))
    towards = float(np.arctan2(away[1], away[0]))
    line = max((base, base + np.pi / 2), key=lambda yaw: abs(np.sin(yaw - towards)))
    fingers = quat_matrix(hand_quat)[:2, 1]
    now = float(np.arctan2(fingers[1], fingers[0]))
    return now + (line - now + np.pi / 2) % np.pi - np.pi / 2


class ScriptedStack:
    """Above cubeA, descend, close, lift, above cubeB, descend, open, back up; phases switch on
    robosuite's ``robot0_eef_pos``, ``cubeA_pos`` and ``cubeB_pos``. While carrying, it steers
    cubeA itself (the cube moves with the hand). The hand points down throughout, its fingers
    along a side of cubeA, the side across the way to cubeB (:func:`grasp_yaw`)."""

    CLOSE_STEPS = 8
    OPEN_STEPS = 6
    CARRY_CLEARANCE = 0.06  # cubeA's bottom this far above cubeB's top on the way over
    DROP = 0.006  # cubeA's bottom this far above cubeB's top when it lets go
    HALF_A, HALF_B = 0.02, 0.025  # robosuite Stack's cube half sizes
    TURNED = np.radians(8.0)  # the hand descends once turned this close to its orientation target

    def __init__(self) -> None:
        self.phase = "above_a"
        self.count = 0
        self.hand: np.ndarray | None = None  # the hand's orientation target, chosen at the first step
        self.turned = False

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        eef = np.asarray(obs["robot0_eef_pos"], dtype=np.float64)
        a = np.asarray(obs["cubeA_pos"], dtype=np.float64)
        b = np.asarray(obs["cubeB_pos"], dtype=np.float64)
        if self.hand is None:
            self.hand = downward_hand(grasp_yaw(obs["cubeA_quat"], b - a, obs["robot0_eef_quat"]))
        rest = b + [0.0, 0.0, self.HALF_B + self.HALF_A]  # cubeA's centre resting on cubeB
        u = np.zeros(7)
        turn = rotation_vector(self.hand @ quat_matrix(obs["robot0_eef_quat"]).T)
        self.turned = bool(np.linalg.norm(turn) < self.TURNED)
        u[3:6] = np.clip(TURN_GAIN * turn, -1.0, 1.0)
        if self.phase in ("above_a", "descend_a", "close", "retreat"):
            target, grip = self._reach(eef, a)
            u[:3] = np.clip(GAIN * (target - eef), -1.0, 1.0)
        else:
            target, grip = self._carry(a, rest)
            u[:3] = np.clip(GAIN * (target - a), -1.0, 1.0)
        u[6] = grip
        return u

    def _reach(self, eef: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, float]:
        """The hand's target and grip before the grasp and after letting go."""
        if self.phase == "above_a":
            if np.linalg.norm(a + [0.0, 0.0, 0.08] - eef) < 0.01 and self.turned:
                self.phase = "descend_a"
            else:
                return a + [0.0, 0.0, 0.08], -1.0
        if self.phase == "descend_a":
            if abs(eef[2] - a[2]) < 0.01 and np.linalg.norm((eef - a)[:2]) < 0.01:
                self.phase = "close"
            else:
                return a + [0.0, 0.0, -0.005], -1.0
        if self.phase == "close":
            self.count += 1
            if self.count >= self.CLOSE_STEPS:
                self.phase, self.count = "lift", 0
            return eef.copy(), 1.0
        return np.array([eef[0], eef[1], a[2] + 0.12]), -1.0  # retreat

    def _carry(self, a: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, float]:
        """cubeA's target and the grip while it is held: up, over cubeB, down, open."""
        high = rest + [0.0, 0.0, self.CARRY_CLEARANCE]
        if self.phase == "lift":
            if a[2] > high[2] - 0.01:
                self.phase = "above_b"
            else:
                return np.array([a[0], a[1], high[2]]), 1.0
        if self.phase == "above_b":
            if np.linalg.norm((a - high)[:2]) < 0.006:
                self.phase = "descend_b"
            else:
                return high, 1.0
        if self.phase == "descend_b":
            low = rest + [0.0, 0.0, self.DROP]
            if abs(a[2] - low[2]) < 0.004 and np.linalg.norm((a - low)[:2]) < 0.006:
                self.phase = "open"
            else:
                return low, 1.0
        self.count += 1
        if self.count >= self.OPEN_STEPS:
            self.phase = "retreat"
        return a.copy(), -1.0


def stack_env_kwargs(max_steps: int = 200) -> dict[str, Any]:
    """Every keyword given to ``robosuite.make("Stack", ...)``: the Panda's default composite controller
    (arm OSC_POSE), 20 Hz, object observations, no cameras, robosuite's sparse reward."""
    from gcl.envs.robosuite_common import panda_controller_config

    return {"robots": "Panda", "controller_configs": panda_controller_config("OSC_POSE"), "control_freq": 20,
            "has_renderer": False, "has_offscreen_renderer": False, "use_camera_obs": False,
            "use_object_obs": True, "reward_shaping": False, "ignore_done": True, "horizon": max_steps}


def seed_attempt(seed: int, attempt: int) -> None:
    """Seed numpy's global RNG (robosuite's placement and noise) for attempt ``attempt`` of ``seed``."""
    np.random.seed(int(np.random.SeedSequence([seed, attempt]).generate_state(1)[0]))


def _view(raw: Mapping[str, Any]) -> dict[str, np.ndarray]:
    return robomimic_observation({k: np.array(v) for k, v in raw.items()})


def switch_on_robomimic_observables(env: Any) -> None:
    """Activate the ``joint_pos``/``eef_vel`` observables, as robomimic's ``EnvRobosuite`` does."""
    for name in env.observation_names:
        if "joint_pos" in name or "eef_vel" in name:
            env.modify_observable(observable_name=name, attribute="active", modifier=True)


def reset_recordable(env: Any) -> str:
    """``env.reset()``, then the model reloaded from its own XML and the state restored (robosuite's
    DataCollectionWrapper), so that the XML returned and the first state replay the episode exactly."""
    env.reset()
    xml = env.sim.model.get_xml()
    state = np.array(env.sim.get_state().flatten())
    env.reset_from_xml_string(xml)
    env.sim.reset()
    env.sim.set_state_from_flattened(state)
    env.sim.forward()
    return xml


@dataclass
class Episode:
    """One expert episode: its demo, whether it ends in success, and its first success step."""

    demo: Demo
    success: bool
    first_success: int | None


def record_episode(env: Any, expert: Expert, max_steps: int, after_success: int | None) -> Episode:
    """Run ``expert`` from the env's current state until ``after_success`` steps after the first
    success (from it on, the success step included), or ``max_steps`` (always with None)."""
    raw = env._get_observations(force_update=True)
    obs, states, actions, rewards, dones = [_view(raw)], [], [], [], []
    first = None
    for t in range(max_steps):
        states.append(np.array(env.sim.get_state().flatten()))
        u = np.asarray(expert(raw), dtype=np.float64)
        _, reward, _, _ = env.step(u)
        # the observation of the state the next action acts on, as robomimic extracts it from the
        # states: MuJoCo's step leaves positions one substep behind qpos until the next forward pass
        env.sim.forward()
        raw = env._get_observations(force_update=True)
        success = bool(env._check_success())
        obs.append(_view(raw))
        actions.append(u)
        rewards.append(float(reward))
        if success and first is None:
            first = t
        dones.append(int(success))
        if first is not None and after_success is not None and t - first + 1 >= after_success:
            break
    dones[-1] = 1
    demo = Demo(actions=np.stack(actions), obs={k: np.stack([o[k] for o in obs]) for k in obs[0]},
                states=np.stack(states), rewards=np.asarray(rewards), dones=np.asarray(dones, np.int64))
    return Episode(demo, bool(env._check_success()), first)


def make_demos(env_name: str, env_kwargs: Mapping[str, Any], expert: Callable[[], Expert], demos: int,
               seed: int = 0, max_steps: int = 200, after_success: int | None = 10,
               max_attempts: int | None = None) -> tuple[list[Episode], int]:
    """``demos`` successful episodes of a fresh ``expert()`` each, and the attempts it took; fewer
    when ``max_attempts`` (default 3 × demos + 10) runs out. numpy's global RNG is restored."""
    from gcl.robosuite_compat import import_robosuite

    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    rs = import_robosuite()
    limit = max_attempts if max_attempts is not None else 3 * demos + 10
    rng_state = np.random.get_state()
    env, kept, attempts = None, [], 0
    try:
        seed_attempt(seed, 0)
        env = rs.make(env_name, **env_kwargs)
        switch_on_robomimic_observables(env)
        while len(kept) < demos and attempts < limit:
            attempts += 1
            seed_attempt(seed, attempts)
            xml = reset_recordable(env)
            episode = record_episode(env, expert(), max_steps, after_success)
            if episode.success:
                episode.demo.model_file = xml
                kept.append(episode)
    finally:
        if env is not None:
            env.close()
        np.random.set_state(rng_state)
    return kept, attempts


def write_stack_file(path: Path | str, demos: int = 4, valid: int = 1, seed: int = 0, max_steps: int = 120,
                     after_success: int | None = 10) -> dict[str, Any]:
    """A robomimic-schema Stack (Panda) file of :class:`ScriptedStack` demos, the last ``valid`` in
    ``mask/valid``; returns ``{"path", "attempts", "lengths", "first_success"}``. A RuntimeError
    when the expert succeeds fewer than ``demos`` times."""
    if demos < 1 or not 0 <= valid <= demos or seed < 0:
        raise ValueError(f"demos {demos}, valid {valid}, seed {seed}: need demos >= 1, 0 <= valid <= demos, seed >= 0")
    from gcl.robosuite_compat import import_robosuite

    kwargs = stack_env_kwargs(max_steps)
    kept, attempts = make_demos("Stack", kwargs, ScriptedStack, demos, seed, max_steps, after_success)
    if len(kept) < demos:
        raise RuntimeError(f"{path}: the scripted Stack expert succeeded {len(kept)} times in {attempts} attempts, "
                           f"{demos} demos wanted")
    names = [f"demo_{i}" for i in range(demos)]
    write_robomimic(path, {n: e.demo for n, e in zip(names, kept, strict=True)},
                    robomimic_env_args("Stack", kwargs, import_robosuite().__version__),
                    masks={"train": names[: demos - valid], "valid": names[demos - valid:]})
    return {"path": str(path), "attempts": attempts, "lengths": [len(e.demo.actions) for e in kept],
            "first_success": [e.first_success for e in kept]}
