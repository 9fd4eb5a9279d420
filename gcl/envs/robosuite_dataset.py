"""A task built from a demonstration file's own simulator description (robomimic ``env_args`` or
robosuite ``env_info``): the user's demos, not ours, define the problem.

The description (:class:`DatasetTaskSpec`, plain JSON) names the robosuite environment and its
constructor arguments (robot, controller config, control frequency, cameras, image size), the
observations that make up x_t (:class:`StateMap`), the horizon, and the conditions: each demo's
initial MuJoCo state, restored exactly (robosuite's ``reset_from_xml_string`` with the demo's model
XML, then ``set_state_from_flattened``), never re-sampled. There is no hand-written true cost:
success is the environment's own ``_check_success`` and the reward its ``reward``, both read from
the live env during a rollout (``Env.success`` / ``Env.reward``). The spec is written into a run, so
evaluation rebuilds the task without the dataset.
"""

from __future__ import annotations

from collections import OrderedDict

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcl.envs.base import Condition, Expert, Task
from gcl.envs.robosuite_common import import_robosuite, isolated_global_rng
from gcl.errors import UserError

VELOCITY = "@vel"  # a state entry "<obs>@vel" is the finite-difference velocity of that observation
_ENTRY = re.compile(r"^(?P<key>[^\[@]+)(\[(?P<start>\d+):(?P<stop>\d+)\])?(?P<vel>@vel)?$")

# x_t by default, per robosuite environment: the end effector's position and velocity, the gripper
# joints, and what the task's success depends on: the objects' positions, Square's nut orientation
# (the nut fits its peg only turned right), Door's hinge and latch angles and its handle. "a|b": a if
# the dataset has it, else b: robomimic's files hold the objects as one "object" vector, whose
# slices here are those of robosuite <= 1.4 (robomimic's v0.1/v0.3 files); :func:`default_state`
# gives them in the recording release's layout (gcl.robosuite_compat.OBJECT_LAYOUTS), the layout
# in which the live env gives "object" too.
_ROBOT = ("robot0_eef_pos", "robot0_eef_pos@vel", "robot0_gripper_qpos")
DEFAULT_STATES: dict[str, tuple[str, ...]] = {
    "Lift": (*_ROBOT, "cube_pos|object[0:3]"),
    "Stack": (*_ROBOT, "cubeA_pos|object[0:3]", "cubeB_pos|object[7:10]"),
    "PickPlaceCan": (*_ROBOT, "Can_pos|object[0:3]"),
    "NutAssemblySquare": (*_ROBOT, "SquareNut_pos|object[0:3]", "SquareNut_quat|object[3:7]"),
    "Door": (*_ROBOT, "handle_pos|object[3:6]", "hinge_qpos|object[12:13]", "handle_qpos|object[13:14]"),
}


def default_state(env_name: str, layout: str) -> tuple[str, ...]:
    """The default x_t of ``env_name`` for a file recorded in ``layout``: each ``named|object[a:b]``
    entry's slice is where that release's ``object`` holds the named observable (robosuite 1.5
    reordered PickPlaceCan's, NutAssemblySquare's, Stack's and Door's)."""
    from gcl import robosuite_compat as compat

    out = []
    for entry in DEFAULT_STATES.get(env_name, ()):
        named, alternative, _ = entry.partition("|")
        out.append(f"{named}|{compat.object_slice(env_name, named, layout)}" if alternative else entry)
    return tuple(out)


def parse_entry(entry: str) -> tuple[str, slice | None, bool]:
    """``KEY``, ``KEY[a:b]`` (values a..b−1 of the observation) or either with ``@vel``:
    (observation key, slice or None, velocity?)."""
    m = _ENTRY.match(entry.strip())
    if m is None:
        raise UserError(f"train.state: {entry!r}: expected KEY, KEY[a:b] or KEY@vel")
    part = slice(int(m["start"]), int(m["stop"])) if m["start"] is not None else None
    return m["key"], part, m["vel"] is not None


# constructor arguments of the recording machine that a rebuilt env must not take over
# robosuite envs a dataset task keeps, one per demo model XML (a Lift file's demos differ in the
# cube's size): going back to a kept model is a deterministic reset, where loading a model builds a
# new sim (and render context). An env takes about 0.1 GB without a renderer and 0.4 GB with
# robosuite's offscreen one (its buffers), so a task with cameras keeps one and reloads
MODEL_ENVS = 16
MODEL_ENVS_RENDERED = 1
_OVERRIDDEN = ("has_renderer", "has_offscreen_renderer", "use_camera_obs", "ignore_done", "horizon", "hard_reset",
               "renderer", "render_camera", "render_gpu_device_id")


@dataclass(frozen=True)
class StateMap:
    """x_t from named observations: each entry is an observation key (its values in order) or
    ``key@vel``, its velocity (x_t − x_{t−1}) / dt, zero at t = 0. The same map turns a dataset's
    named features and a live env's observation dicts into x_t."""

    entries: tuple[str, ...]
    widths: tuple[int, ...]
    dt: float

    @property
    def names(self) -> tuple[str, ...]:
        out: list[str] = []
        for entry, width in zip(self.entries, self.widths, strict=True):
            key, part, vel = parse_entry(entry)
            base = key + (f"_{part.start}_{part.stop}" if part is not None else "") + ("_vel" if vel else "")
            out += [base] if width == 1 else [f"{base}_{i}" for i in range(width)]
        return tuple(out)

    @staticmethod
    def source_key(entry: str) -> str:
        return parse_entry(entry)[0]

    def values(self, entry: str, observation: np.ndarray) -> np.ndarray:
        """The entry's values of one observation array (..., width of the observation)."""
        _, part, _ = parse_entry(entry)
        return observation if part is None else observation[..., part]

    def sequence(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        """(T, dX) from per-key arrays (T, width) of one episode; a key may be robomimic's name or
        robosuite's (:data:`gcl.robosuite_compat.ALIASES`)."""
        from gcl.robosuite_compat import observation

        parts = []
        for entry in self.entries:
            values = np.asarray(observation(observations, self.source_key(entry)), dtype=np.float64)
            values = self.values(entry, values.reshape(len(values), -1))
            if parse_entry(entry)[2]:
                values = np.vstack([np.zeros((1, values.shape[1])), np.diff(values, axis=0) / self.dt])
            parts.append(values)
        return np.concatenate(parts, axis=1)

    def live(self) -> "LiveStateMap":
        return LiveStateMap(self)

    def to_json(self) -> dict[str, Any]:
        return {"entries": list(self.entries), "widths": list(self.widths), "dt": self.dt}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "StateMap":
        return cls(tuple(d["entries"]), tuple(int(w) for w in d["widths"]), float(d["dt"]))


@dataclass
class LiveStateMap:
    """:class:`StateMap` applied step by step to a live env's observation dicts."""

    map: StateMap
    _previous: dict[str, np.ndarray] = field(default_factory=dict)

    def __call__(self, obs: dict[str, Any], first: bool) -> np.ndarray:
        """x_t of one observation dict; robomimic's names and robosuite's both resolve."""
        from gcl.robosuite_compat import observation

        parts, current = [], {}
        for entry in self.map.entries:
            raw = observation(obs, self.map.source_key(entry))
            values = self.map.values(entry, np.asarray(raw, dtype=np.float64).reshape(-1))
            current[entry] = values.copy()
            if parse_entry(entry)[2]:
                prev = self._previous.get(entry)
                values = np.zeros_like(values) if first or prev is None else (values - prev) / self.map.dt
            parts.append(values)
        self._previous = current
        return np.concatenate(parts)


@dataclass(frozen=True)
class DatasetTaskSpec:
    """Everything needed to rebuild a dataset task (JSON via :meth:`to_json`).

    ``conditions[split]`` lists ``{"demo": name, "initial_state": [...], "model_file": path or None}``;
    model files are relative to the folder the task is built with.
    """

    env_name: str
    env_kwargs: dict[str, Any]
    state: StateMap
    action_names: tuple[str, ...]
    horizon: int
    cameras: tuple[str, ...]
    conditions: dict[str, list[dict[str, Any]]]
    source: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"env_name": self.env_name, "env_kwargs": self.env_kwargs, "state": self.state.to_json(),
                "action_names": list(self.action_names), "horizon": self.horizon, "cameras": list(self.cameras),
                "conditions": self.conditions, "source": self.source}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "DatasetTaskSpec":
        try:
            return cls(str(d["env_name"]), dict(d["env_kwargs"]), StateMap.from_json(d["state"]),
                       tuple(d["action_names"]), int(d["horizon"]), tuple(d["cameras"]),
                       {k: list(v) for k, v in d["conditions"].items()}, str(d.get("source", "")))
        except (KeyError, TypeError, ValueError) as exc:
            raise UserError(f"dataset task: {exc}: missing or invalid") from None


class RobosuiteDatasetTask(Task):
    """The :class:`Task` of a robosuite demo file: its env, its observations, its demos' starts."""

    def __init__(self, spec: DatasetTaskSpec, root: Path) -> None:
        self.spec, self.root = spec, Path(root)
        self.name = f"dataset:{spec.env_name}"
        self.state_names = spec.state.names
        self.action_names = tuple(spec.action_names)
        self.horizon = int(spec.horizon)
        self.dt = float(spec.state.dt)
        self.cameras = tuple(spec.cameras)
        self.action_low = -np.ones(len(self.action_names))
        self.action_high = np.ones(len(self.action_names))
        self._env: Any = None  # the env episodes run on now, and its fast step
        self._fast_step: Any = None
        self._loaded_xml: str | None = None  # the demo model XML it holds (None: robosuite's own)
        # the kept envs by the demo model XML each holds, least recently used first
        self._envs: OrderedDict[str, tuple[Any, Any]] = OrderedDict()
        self.model_envs = MODEL_ENVS_RENDERED if self.cameras else MODEL_ENVS  # at most this many kept
        self._owner: object | None = None

    # -- the simulator -------------------------------------------------------------------------
    def robosuite(self) -> Any:
        """The robosuite env episodes run on now (one per demo model XML, ``model_envs`` at most,
        switched by :meth:`restore`), each rebuilt from the file's description: the arguments of an
        older robosuite converted (:func:`gcl.robosuite_compat.convert_env_kwargs`), its demos' model
        XMLs upgraded when restored (``accept_old_models``), robomimic's observations added in the
        recording release's layout (``install_robomimic_view``)."""
        if self._env is None:
            self._env, self._fast_step = self._build()
        return self._env

    def _build(self) -> tuple[Any, Any]:
        """A new robosuite env of the file's description and its fast step."""
        from gcl import robosuite_compat as compat
        from gcl.envs.fast_osc import fast_step_for

        rs = import_robosuite()
        where = self.spec.source or "dataset"
        kwargs = {k: v for k, v in self.spec.env_kwargs.items() if k not in _OVERRIDDEN}
        try:
            kwargs, self.compat_notes = compat.convert_env_kwargs(self.spec.env_name, kwargs)
        except UserError as exc:
            raise UserError(f"{where}: {exc}") from None
        kwargs.update(has_renderer=False, has_offscreen_renderer=bool(self.cameras), use_camera_obs=False,
                      ignore_done=True, horizon=100_000, hard_reset=False)
        try:
            with isolated_global_rng(0):
                env = rs.make(self.spec.env_name, **kwargs)
        except Exception as exc:  # robosuite raises many kinds for a bad description
            raise UserError(f"{where}: env_args: robosuite could not build "
                            f"{self.spec.env_name!r}: {type(exc).__name__}: {exc}") from None
        layout = compat.recorded_layout(self.spec.env_kwargs)
        if layout == compat.OLD_LAYOUT:
            compat.accept_old_models(env, compat.robot_names(kwargs))
        keys = tuple(dict.fromkeys(StateMap.source_key(e) for e in self.spec.state.entries))
        try:
            compat.install_robomimic_view(env, self.spec.env_name, layout, keys)
        except UserError as exc:
            env.close()
            raise UserError(f"{where}: {exc}") from None
        low, high = env.action_spec
        if len(low) != len(self.action_names):
            env.close()
            raise UserError(f"{self.spec.source}: action: the rebuilt env takes {len(low)} actions, the demos "
                            f"have {len(self.action_names)}")
        self.action_low, self.action_high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
        return env, fast_step_for(env)

    def _hold(self, xml: str) -> bool:
        """Make the env that holds model ``xml`` the current one: a kept env, else a new one (while
        fewer than ``model_envs`` are kept), else the least recently used one, reloaded. True
        when it still has to load ``xml``."""
        kept = self._envs.pop(xml, None)
        if kept is not None:
            self._envs[xml] = kept
            self._env, self._fast_step = kept
            self._loaded_xml = xml
            return False
        if self._loaded_xml is not None:  # the current env keeps its model for a later switch back
            if len(self._envs) >= self.model_envs:
                _, (self._env, self._fast_step) = self._envs.popitem(last=False)
            else:
                self._env, self._fast_step = self._build()
        self._envs[xml] = (self._env, self._fast_step)
        self._loaded_xml = xml
        return True

    @property
    def step_path(self) -> str:
        """``fast`` (:class:`gcl.envs.fast_osc.FastOSCStep`) or ``robosuite`` (its ``env.step``)."""
        self.robosuite()
        return "robosuite" if self._fast_step is None else "fast"

    def step(self, action: np.ndarray) -> float:
        """One control step of the env; its reward. robosuite's OSC and physics through
        :class:`gcl.envs.fast_osc.FastOSCStep` where it covers the env, else robosuite's ``env.step``."""
        env = self.robosuite()
        if self._fast_step is None:
            return float(env.step(action)[1])
        self._fast_step.step(action)
        return float(env.reward(action))

    def restore(self, condition: Condition) -> dict[str, Any]:
        """Reset the env fully, then set the condition's demo start exactly; its observation dict.

        Fully, because robosuite keeps state outside MuJoCo's (the gripper's integrated command, the
        controllers' cached robot state, the ``recent_*`` buffers, the timestep) and MuJoCo keeps
        its solver warm start: without the reset an episode inherits the last one's. A model XML no
        kept env holds loads as robomimic's ``reset_to`` does, into an env of its own; an env that
        holds it already gets the same deterministic reset without rebuilding the sim
        (deterministic: objects keep the model's placement, which for Door lives in the model
        itself).
        """
        self.robosuite()
        params = condition.params
        xml = None
        if params.get("model_file"):
            path = self.root / params["model_file"]
            if not path.is_file():
                raise UserError(f"{path}: model file of condition {condition.name}: not found")
            xml = path.read_text()
        with isolated_global_rng(0):
            load = False
            if xml is not None and xml != self._loaded_xml:
                load = self._hold(xml)
            env = self._env
            if load:
                env.reset_from_xml_string(env.edit_model_xml(xml))  # asset paths of this machine
            else:
                env.deterministic_reset = True
                try:
                    env.reset()
                finally:
                    env.deterministic_reset = False
            env.sim.reset()  # as robomimic's reset_to: MuJoCo's data back to the model's defaults
        state = np.asarray(params["initial_state"], dtype=np.float64)
        if state.shape != env.sim.get_state().flatten().shape:
            raise UserError(f"condition {condition.name}: initial_state: {state.size} values, the rebuilt env's "
                            f"MuJoCo state has {env.sim.get_state().flatten().size}")
        # robomimic's reset_to: the state restored, then forward. The controllers' first step still
        # sees the robot state they cached at the reset (robosuite refreshes it after a control
        # step), as when the demos were recorded and as robomimic replays them
        env.sim.set_state_from_flattened(state)
        env.sim.forward()
        return env._get_observations(force_update=True)

    # -- the Task interface --------------------------------------------------------------------
    def fixed_conditions(self, split: str) -> list[Condition]:
        return [Condition(self.name, split, i, dict(c)) for i, c in enumerate(self.spec.conditions.get(split, []))]

    def draw_condition(self, rng: np.random.Generator) -> dict[str, Any]:
        """A start from the env's own initializer, so random conditions are the env's distribution:
        robosuite's non-deterministic reset (the robot's initialization noise, the placement sampler)
        with numpy's global RNG seeded from ``rng``, on the model XML of a training demo ``rng`` picks.
        The params hold the MuJoCo state it gives and that model file, so :meth:`restore` repeats it
        exactly. An env whose initializer moves model bodies (Door's door) is refused: a condition is a
        state on a demo's model and cannot carry them. A state equal to a fixed start is drawn again."""
        train = self.fixed_conditions("train")
        if not train:
            raise UserError(f"task {self.name}: conditions: no training demos whose model to draw conditions on")
        fixed = [np.asarray(c.params["initial_state"], dtype=np.float64)
                 for split in ("train", "test") for c in self.fixed_conditions(split)]
        while True:
            base = train[int(rng.integers(len(train)))]
            seed = int(rng.integers(2**32))
            self.restore(base)  # the base's model loaded as its own condition loads it
            self._owner = None  # an episode in progress refuses to step on the sim this draw resets
            env = self.robosuite()
            model = env.sim.model._model
            placed = model.body_pos.copy(), model.body_quat.copy()
            env.deterministic_reset = False
            with isolated_global_rng(seed):
                env.reset()  # sim.reset, then robosuite's _reset_internal: noise and placement
            moved = np.flatnonzero((np.abs(model.body_pos - placed[0]).max(axis=1) > 1e-9)
                                   | (np.abs(model.body_quat - placed[1]).max(axis=1) > 1e-9))
            # the model back as its XML loads it (PickPlace's visual markers differ by the XML's round-off)
            model.body_pos[:], model.body_quat[:] = placed
            if moved.size:
                bodies = ", ".join(str(env.sim.model.body_id2name(int(i))) for i in moved)
                raise UserError(f"task {self.name}: random conditions: not supported for {self.spec.env_name}: "
                                f"robosuite's initializer places {bodies} by moving model bodies, which a "
                                "condition (a MuJoCo state on a demo's model XML) does not carry")
            state = np.asarray(env.sim.get_state().flatten(), dtype=np.float64)
            if not any(np.array_equal(state, s) for s in fixed):
                return {"initial_state": [float(v) for v in state], "model_file": base.params.get("model_file"),
                        "model_of": base.params.get("demo")}

    def make_env(self, condition: Condition) -> "DatasetEnv":
        self._check_condition(condition)
        return DatasetEnv(self, condition)

    def replay_frames(self, condition: Condition, states: np.ndarray, cameras: tuple[str, ...],
                      height: int, width: int) -> list[tuple[np.ndarray, ...]]:
        """The frames of ``cameras`` at each recorded MuJoCo state of an episode that starts from
        ``condition``, drawn by :meth:`DatasetEnv.render` on the condition's own model: the frames a
        rollout through these states would see."""
        env = self.make_env(condition)
        try:
            env.reset()
            sim = self.robosuite().sim
            size = sim.get_state().flatten().size
            frames = []
            for t, state in enumerate(np.asarray(states, dtype=np.float64)):
                if state.shape != (size,):
                    raise UserError(f"condition {condition.name}: step {t}: sim_state: {state.size} values, the "
                                    f"env's MuJoCo state has {size}")
                sim.set_state_from_flattened(state)
                sim.forward()
                frames.append(tuple(env.render(c, height, width) for c in cameras))
        finally:
            env.close()
            self._owner = None  # the replay leaves the sim where no episode can go on
        return frames

    def true_cost(self, X: np.ndarray, U: np.ndarray, condition: Condition) -> np.ndarray:
        raise UserError(f"task {self.name}: true cost: a dataset task has none; it is scored by the env's own "
                        "success check and reward")

    def final_distance(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        raise UserError(f"task {self.name}: final distance: a dataset task has none; it is scored by the env's "
                        "own success check and reward")

    def success(self, X: np.ndarray, condition: Condition) -> np.ndarray:
        raise UserError(f"task {self.name}: success: a dataset task's success is the env's own check, read "
                        "during the rollout")

    def expert(self, condition: Condition, rng: np.random.Generator, noise: float | None = None) -> Expert:
        raise UserError(f"task {self.name}: expert: a dataset task has no expert; its demos are the data")

    def close(self) -> None:
        envs = [env for env, _ in self._envs.values()]
        if self._env is not None and all(env is not self._env for env in envs):
            envs.append(self._env)
        for env in envs:
            env.close()
        self._envs.clear()
        self._env, self._loaded_xml, self._fast_step = None, None, None

    def describe(self) -> dict[str, Any]:
        """The spec as JSON, for the run directory."""
        return self.spec.to_json()


class DatasetEnv:
    """One episode on the task's shared robosuite env, from a demo's initial state."""

    def __init__(self, task: RobosuiteDatasetTask, condition: Condition) -> None:
        self.task, self.condition = task, condition
        self._map = task.spec.state.live()
        self._reward = 0.0

    def reset(self) -> np.ndarray:
        """The condition's start after a full reset (:meth:`RobosuiteDatasetTask.restore`); this
        episode's own state (reward, velocity history) starts over too, so a reset env repeats."""
        obs = self.task.restore(self.condition)
        self.task._owner = self
        self._map = self.task.spec.state.live()
        self._reward = 0.0
        return self._map(obs, first=True)

    def step(self, u: np.ndarray) -> np.ndarray:
        if self.task._owner is not self:
            raise UserError(f"task {self.task.name}: episode: another episode was reset since this one; "
                            "robosuite tasks share one simulator, run their episodes one at a time")
        self._reward = self.task.step(self.task.check_action(u))
        env = self.task.robosuite()
        # observations of the state reached, as robomimic extracts them from states: MuJoCo's step
        # leaves positions one substep behind qpos until the next forward pass
        env.sim.forward()
        return self._map(env._get_observations(force_update=True), first=False)

    def reward(self) -> float:
        """The env's reward for the last step."""
        return self._reward

    def success(self) -> bool:
        """The env's own success check (robosuite ``_check_success``) in the current state."""
        return bool(self.task.robosuite()._check_success())

    def render(self, camera: str, height: int, width: int) -> np.ndarray:
        """robosuite's own offscreen frame, flipped upright (MuJoCo renders OpenGL-style, row 0 at the
        bottom; robomimic stores frames with row 0 at the top)."""
        if camera not in self.task.cameras:
            raise UserError(f"task {self.task.name}: camera: {camera!r} not among {self.task.cameras}")
        frame = self.task.robosuite().sim.render(camera_name=camera, height=int(height), width=int(width))
        return np.ascontiguousarray(frame[::-1])

    def close(self) -> None:
        """Ends the episode; the env stays with the task."""
