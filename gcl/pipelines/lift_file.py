"""A robomimic-format Lift (Panda) demo file made with robosuite and a scripted expert.

    .venv/bin/python scripts/make_robomimic_lift.py --output lift.hdf5 [--demos 12] [--valid 2]
        [--seed 0] [--image-size 84] [--camera agentview] [--no-images] [--max-steps 120]
        [--schema robosuite|robomimic]

(the script calls :func:`main`; tests and benchmarks call :func:`make_lift_file`). A progress bar on
stderr counts the demos kept and the attempts.

The demos come from robosuite's own API; the file is written by ``gcl.pipelines.robomimic_export``
(h5py + numpy, robomimic's layout, checked against the robosuite-1.4.1/robomimic-0.3 files in
tests/data/robomimic/ by tests/pipelines/test_robomimic_export.py; no gcl dataset writer). The env is
``robosuite.make("Lift", robots="Panda", controller_configs=<the Panda's default composite
controller, arm OSC_POSE>, control_freq=20, reward_shaping=True, use_object_obs=True,
ignore_done=True, camera ...)``; robosuite places the cube itself, numpy's global RNG seeded
before every reset from ``--seed`` and the attempt number (``SeedSequence([seed, attempt])``,
attempt 0 before ``robosuite.make``).
Each reset is followed by robosuite's DataCollectionWrapper trick (reload the model from its own
XML and restore the state) so that ``model_file`` + ``states[0]`` reproduce the demo exactly.
A scripted expert (above the cube, descend, close, lift; phases switch on robosuite's
``robot0_eef_pos`` and ``cube_pos``) acts until a few steps after success or ``--max-steps``, so
lengths differ; only demos where ``env._check_success()`` holds at the end are kept.

The file follows robomimic's schema (``robomimic/envs/env_robosuite.py`` and
``scripts/dataset_states_to_obs.py``):

- ``data.attrs["env_args"]``: JSON ``{"env_name": "Lift", "env_version", "type": 1,
  "env_kwargs": {every keyword passed to robosuite.make}}``; ``data.attrs["total"]``;
- ``data/demo_i/actions`` (T, 7), ``states`` (T, 1 + nq + nv) from ``env.sim.get_state().flatten()``,
  ``rewards`` (T,) (shaped reward of action t), ``dones`` (T,) int (robomimic's done_mode 2: 1 once
  the task succeeds and at the last step), ``obs/<key>`` for every key of robosuite's observation
  dict (``robot0_*``, ``cube_pos``, ``cube_quat``, ``gripper_to_cube_pos``, the concatenations
  ``robot0_proprio-state`` and ``object-state``, and ``<camera>_image`` uint8 (T, H, W, 3) stored
  upright, row 0 the top of the scene; robomimic's own files hold its env wrapper's view instead:
  ``object`` for ``object-state``, no per-object keys, no ``proprio-state``); obs and states at
  step t are those before action t; ``attrs["num_samples"]`` and
  ``attrs["model_file"]`` (``env.sim.model.get_xml()`` right after reset);
- ``mask/train``, ``mask/valid``: bytes demo names (the last ``--valid`` demos are valid).

``--schema robomimic`` writes robomimic's own observation view instead, as robomimic's
``dataset_states_to_obs.py`` would through its ``EnvRobosuite`` wrapper: ``obs/object``
(= ``object-state``), every ``robot0_*`` key but ``robot0_proprio-state`` (the wrapper's
``joint_pos``/``eef_vel`` observables switched on), ``<camera>_image`` upright; plus ``next_obs``
(the observations after each action), ``env_args`` dumped with indent 4. Under robosuite 1.5.1 the
keys differ from a robosuite 1.4.1 file only where robosuite's observables do: no
``robot0_eef_vel_lin``/``robot0_eef_vel_ang``, an extra ``robot0_eef_quat_site``.

Prints one line: the file, the demo count and the scripted expert's success rate.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gcl.pipelines.robomimic_export import Demo, robomimic_observation, write_robomimic
from gcl.pipelines.scripted_demos import reset_recordable, seed_attempt, switch_on_robomimic_observables

SCHEMAS = ("robosuite", "robomimic")
TABLE_TOP = 0.8
AFTER_SUCCESS = 5  # steps kept after the cube is first lifted
CLOSE_STEPS = 8


class ScriptedLift:
    """Above the cube, descend, close, lift; phases switch on the observed positions."""

    GAIN = 1.0 / 0.05 * 0.6  # OSC_POSE input 1 = 5 cm

    def __init__(self) -> None:
        self.phase = "above"
        self.closing = 0

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        eef = np.asarray(obs["robot0_eef_pos"], dtype=np.float64)
        cube = np.asarray(obs["cube_pos"], dtype=np.float64)
        if self.phase == "above":
            target, grip = cube + [0.0, 0.0, 0.08], -1.0
            if np.linalg.norm(target - eef) < 0.01:
                self.phase = "descend"
        if self.phase == "descend":
            target, grip = cube + [0.0, 0.0, -0.005], -1.0
            if abs(eef[2] - cube[2]) < 0.01 and np.linalg.norm((eef - cube)[:2]) < 0.01:
                self.phase = "close"
        if self.phase == "close":
            target, grip = eef.copy(), 1.0
            self.closing += 1
            if self.closing >= CLOSE_STEPS:
                self.phase = "lift"
        if self.phase == "lift":
            target, grip = np.array([cube[0], cube[1], TABLE_TOP + 0.25]), 1.0
        u = np.zeros(7)
        u[:3] = np.clip(self.GAIN * (target - eef), -1.0, 1.0)
        u[6] = grip
        return u


def observations(raw: dict[str, np.ndarray], flip: bool) -> dict[str, np.ndarray]:
    """Every key of robosuite's observation dict, camera images turned upright when ``flip``."""
    return {k: np.array(v[::-1] if flip and k.endswith("_image") else v) for k, v in raw.items()}


def env_kwargs(image_size: int, camera: str, images: bool, max_steps: int) -> dict[str, Any]:
    """Every keyword given to ``robosuite.make`` (also stored in ``env_args``)."""
    from gcl.envs.robosuite_common import panda_controller_config  # mujoco: imported when a file is made

    return {
        "robots": "Panda", "controller_configs": panda_controller_config("OSC_POSE"), "control_freq": 20,
        "has_renderer": False, "has_offscreen_renderer": images, "use_camera_obs": images,
        "camera_names": [camera], "camera_heights": image_size, "camera_widths": image_size,
        "camera_depths": False, "use_object_obs": True, "reward_shaping": True, "ignore_done": True,
        "horizon": max_steps,
    }


def _record(env: Any, flip: bool, max_steps: int, robomimic: bool = False,
            expert: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None) -> dict[str, Any]:
    """One episode of ``expert`` (default: a fresh :class:`ScriptedLift`) from the env's current reset
    state; with ``robomimic`` the obs are robomimic's view and hold one more row, the observations
    after the last action."""
    view = (lambda raw: robomimic_observation(observations(raw, flip))) if robomimic else \
        (lambda raw: observations(raw, flip))
    raw = env._get_observations(force_update=True)
    expert = expert if expert is not None else ScriptedLift()
    obs, states, actions, rewards, dones = [], [], [], [], []
    left = None
    for t in range(max_steps):
        obs.append(view(raw))
        states.append(np.array(env.sim.get_state().flatten()))
        u = expert(raw)
        _, reward, _, _ = env.step(u)
        # the observations of the state the next action acts on, as robomimic's dataset_states_to_obs
        # extracts them from the states: MuJoCo's step leaves positions one substep behind qpos until
        # the next forward pass
        env.sim.forward()
        raw = env._get_observations(force_update=True)
        success = bool(env._check_success())
        actions.append(u)
        rewards.append(float(reward))
        dones.append(int(success))
        if success and left is None:
            left = AFTER_SUCCESS
        if left is not None:
            left -= 1
            if left <= 0:
                break
    dones[-1] = 1
    if robomimic:
        obs.append(view(raw))
    return {"obs": {k: np.stack([o[k] for o in obs]) for k in obs[0]}, "states": np.stack(states),
            "actions": np.stack(actions), "rewards": np.asarray(rewards), "dones": np.asarray(dones, np.int64),
            "success": bool(env._check_success())}


def _collect(env: Any, flip: bool, robomimic: bool, expert: Callable[[], Any], demos: int, seed: int,
             max_steps: int, limit: int, bar: tqdm) -> tuple[list[dict[str, Any]], int]:
    """Successful episodes until ``demos`` are kept or ``limit`` attempts are made, with the bar."""
    kept: list[dict[str, Any]] = []
    attempts = 0
    with bar:
        while len(kept) < demos and attempts < limit:
            attempts += 1
            seed_attempt(seed, attempts)
            xml = reset_recordable(env)  # replaying model_file + states[0] then gives this demo exactly
            demo = _record(env, flip, max_steps, robomimic, expert())
            if demo["success"]:
                demo["model_file"] = xml
                kept.append(demo)
                bar.update(1)
            bar.set_postfix(attempts=attempts)
    return kept, attempts


def make_lift_file(path: Path | str, demos: int = 12, valid: int = 2, seed: int = 0, image_size: int = 84,
                   camera: str = "agentview", images: bool = True, max_steps: int = 120,
                   max_attempts: int | None = None, schema: str = "robosuite",
                   expert: Callable[[], Callable[[dict[str, np.ndarray]], np.ndarray]] = ScriptedLift,
                   progress: bool | None = None) -> dict[str, Any]:
    """Write the file (atomically) and return ``{"path", "demos", "attempts", "success_rate",
    "lengths", "flipped"}``. numpy's global RNG is restored afterwards. ``schema``: "robosuite"
    (every key of robosuite's observation dict, no next_obs) or "robomimic" (robomimic's view).
    ``expert()`` makes each episode's expert; ``progress``: the bar on stderr (None: when it is a
    terminal)."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    import robosuite
    import robosuite.macros as macros

    if demos < 1 or not 0 <= valid <= demos or seed < 0:
        raise ValueError(f"demos {demos}, valid {valid}, seed {seed}: need demos >= 1, 0 <= valid <= demos, seed >= 0")
    if schema not in SCHEMAS:
        raise ValueError(f"schema {schema!r}: one of {', '.join(SCHEMAS)}")
    robomimic = schema == "robomimic"
    path = Path(path)
    kwargs = env_kwargs(image_size, camera, images, max_steps)
    rng_state = np.random.get_state()
    env = None
    try:
        seed_attempt(seed, 0)
        env = robosuite.make("Lift", **kwargs)
        # robosuite fixes the image convention of its camera observables when the env is built
        flip = images and macros.IMAGE_CONVENTION == "opengl"
        if robomimic:  # as robomimic's EnvRobosuite does right after robosuite.make
            switch_on_robomimic_observables(env)
        kept, attempts = _collect(env, flip, robomimic, expert, demos, seed, max_steps,
                                  max_attempts if max_attempts is not None else 3 * demos + 10,
                                  tqdm(total=demos, desc=f"Lift demos -> {path.name}", unit="demo", file=sys.stderr,
                                       disable=None if progress is None else not progress))
    finally:
        if env is not None:
            env.close()
        np.random.set_state(rng_state)
    if len(kept) < demos:
        raise RuntimeError(f"{path}: the scripted expert succeeded {len(kept)} times in {attempts} attempts, "
                           f"{demos} demos wanted")
    env_args = {"env_name": "Lift", "env_version": robosuite.__version__, "type": 1, "env_kwargs": kwargs}
    names = [f"demo_{i}" for i in range(demos)]
    write_robomimic(
        path,
        {name: Demo(actions=d["actions"], obs=d["obs"], states=d["states"], rewards=d["rewards"], dones=d["dones"],
                    model_file=d["model_file"]) for name, d in zip(names, kept, strict=True)},
        env_args if robomimic else json.dumps(env_args),
        masks={"train": names[: demos - valid], "valid": names[demos - valid:]})
    return {"path": str(path), "demos": demos, "attempts": attempts, "success_rate": demos / attempts,
            "lengths": [len(d["actions"]) for d in kept], "flipped": flip}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", required=True, type=Path, help="HDF5 file to write")
    parser.add_argument("--demos", type=int, default=12, help="successful demos to keep (default 12)")
    parser.add_argument("--valid", type=int, default=2, help="how many of them (the last) go to mask/valid")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--image-size", type=int, default=84, help="camera height and width (default 84)")
    parser.add_argument("--camera", default="agentview")
    parser.add_argument("--no-images", action="store_true", help="low-dimensional observations only (fast)")
    parser.add_argument("--max-steps", type=int, default=120, help="longest demo (default 120 steps)")
    parser.add_argument("--schema", choices=SCHEMAS, default="robosuite",
                        help="obs keys: robosuite's observation dict (default) or robomimic's own view "
                             "(obs/object, robot0_*, next_obs)")
    args = parser.parse_args(argv)
    if args.demos < 1 or not 0 <= args.valid <= args.demos or args.seed < 0:
        parser.error("need --demos >= 1, 0 <= --valid <= --demos and --seed >= 0")
    try:
        out = make_lift_file(args.output, args.demos, args.valid, args.seed, args.image_size, args.camera,
                             not args.no_images, args.max_steps, schema=args.schema)
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 1
    print(f"{out['path']}: {out['demos']} demos ({args.valid} valid), scripted expert success rate "
          f"{out['demos']}/{out['attempts']} = {out['success_rate']:.0%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
