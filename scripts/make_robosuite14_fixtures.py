"""Regenerate tests/data/robomimic/: robomimic v0.3 files recorded under robosuite 1.4.1.

    /tmp/rs14/bin/python scripts/make_robosuite14_fixtures.py [--out tests/data/robomimic]
        [--robomimic-src /tmp/rs14/src/robomimic] [--work DIR] [--keep-work]

Runs only in a venv with robosuite==1.4.1, mujoco 2.3.x, h5py and robomimic 0.3.0 installed
editable from its GitHub source (``pip install -e`` is robomimic's own install; its ``scripts/``
is not a package, so a wheel install cannot run ``convert_robosuite.py``); see
tests/data/robomimic/README.md for the exact setup. Not imported by tests, not part of the package.

For each task the files are made the way a robomimic user makes them from their own demos:

1. ``robosuite.make(env_name, **ENV_KWARGS)`` wrapped in robosuite's own ``DataCollectionWrapper``
   (one folder of ``state_*.npz`` + ``model.xml`` per episode), driven by a short scripted action
   sequence (noisy for all tasks but Lift) instead of a keyboard; numpy seeded per task;
2. :func:`gather_demonstrations_as_hdf5`, robosuite 1.4.1's function of that name
   (``robosuite/scripts/collect_human_demonstrations.py``) with three changes: the actions come from
   the recorder instead of unpickling DataCollectionWrapper's ``action_infos`` (nothing is ever
   unpickled here), episode folders are read in sorted order, and for the tasks whose scripted
   episodes need not succeed (all but Lift) failed episodes are kept; it writes robosuite's native
   ``demo.hdf5``. ``env_info`` is ``ENV_KWARGS`` as JSON: the keywords stored in robomimic's released
   v1.4.1 datasets (the old non-composite OSC_POSE config, ``damping``/``damping_limits`` spelling
   included). For Lift a second ``demo.hdf5`` of the same episodes carries the ``env_info`` that
   ``collect_human_demonstrations.py`` itself stores (:func:`collect_env_info`): that one is
   ``lift/demo.hdf5``;
3. robomimic's ``scripts/conversion/convert_robosuite.py --dataset demo.hdf5`` (env_args, num_samples,
   total, its 90/10 split), then ``scripts/split_train_val.py --dataset demo.hdf5 --ratio R`` so that
   2-3 demos still give a non-empty ``mask/valid`` (robomimic's own script; it seeds numpy with 0);
   the result is robomimic's "raw" ``demo_v141.hdf5`` (kept for Lift and Stack);
4. robomimic's ``scripts/dataset_states_to_obs.py --done_mode 2`` (the command of robomimic's
   ``extract_obs_from_raw_datasets.sh`` for the PH datasets) gives ``low_dim_v141.hdf5``; Lift also
   gets ``image_v141.hdf5`` (``--camera_names agentview --camera_height 84 --camera_width 84
   --compress``). For Stack the script fails in robosuite 1.4.1 (``RAW_ONLY``), so Stack has only
   ``demo_v141.hdf5``.

Prints each written file and its size.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
import tempfile
from glob import glob
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import h5py  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

OSC_POSE = {
    "type": "OSC_POSE", "input_max": 1, "input_min": -1,
    "output_max": [0.05, 0.05, 0.05, 0.5, 0.5, 0.5], "output_min": [-0.05, -0.05, -0.05, -0.5, -0.5, -0.5],
    "kp": 150, "damping": 1, "impedance_mode": "fixed", "kp_limits": [0, 300], "damping_limits": [0, 10],
    "position_limits": None, "orientation_limits": None, "uncouple_pos_ori": True, "control_delta": True,
    "interpolation": None, "ramp_ratio": 0.2,
}
ENV_KWARGS = {
    "has_renderer": False, "has_offscreen_renderer": False, "ignore_done": True, "use_object_obs": True,
    "use_camera_obs": False, "control_freq": 20, "controller_configs": OSC_POSE, "robots": ["Panda"],
    "camera_depths": False, "camera_heights": 84, "camera_widths": 84, "reward_shaping": False,
}


# ----------------------------------------------------------------------------------------------
# scripted action sequences (OSC_POSE delta: input 1 = 5 cm; last entry -1 open, 1 close)
# ----------------------------------------------------------------------------------------------

class Waypoints:
    """Move the eef through phases, each ``(target(env, obs, eef) -> xyz, grip, done(env, obs, eef, t))``;
    a phase ends when its ``done`` holds (``t``: steps spent in it), the last one never."""

    GAIN = 1.0 / 0.05 * 0.6

    def __init__(self, phases, noise: float, rng: np.random.Generator) -> None:
        self.phases, self.noise, self.rng = phases, noise, rng
        self.i, self.t = 0, 0

    def __call__(self, env, obs) -> np.ndarray:
        eef = np.asarray(obs["robot0_eef_pos"], dtype=np.float64)
        while self.i < len(self.phases) - 1 and self.phases[self.i][2](env, obs, eef, self.t):
            self.i, self.t = self.i + 1, 0
        target, grip, _ = self.phases[self.i]
        self.t += 1
        u = np.zeros(7)
        u[:3] = self.GAIN * (np.asarray(target(env, obs, eef)) - eef)
        u[:6] += self.noise * self.rng.standard_normal(6)
        u[:6] = np.clip(u[:6], -1.0, 1.0)
        u[6] = grip
        return u


def _near(target, tol):
    return lambda env, obs, eef, t: np.linalg.norm(np.asarray(target(env, obs, eef)) - eef) < tol


def _after(n):
    return lambda env, obs, eef, t: t >= n


def _pick_phases(grasp, carry=None, place_z=None, close_steps=8, lift_z=1.05):
    """Above the grasp point, descend, close, lift; then (if ``carry``) above the place point, lower, open."""
    above = lambda env, obs, eef: grasp(env, obs) + [0.0, 0.0, 0.08]  # noqa: E731
    at = lambda env, obs, eef: grasp(env, obs)  # noqa: E731
    hold = lambda env, obs, eef: eef  # noqa: E731
    up = lambda env, obs, eef: np.array([eef[0], eef[1], lift_z])  # noqa: E731
    phases = [(above, -1.0, _near(above, 0.01)), (at, -1.0, _near(at, 0.008)),
              (hold, 1.0, _after(close_steps)), (up, 1.0, lambda env, obs, eef, t: eef[2] > lift_z - 0.05)]
    if carry is not None:
        over = lambda env, obs, eef: np.array([*carry(env, obs)[:2], lift_z])  # noqa: E731
        low = lambda env, obs, eef: np.array([*carry(env, obs)[:2], place_z(env, obs)])  # noqa: E731
        phases += [(over, 1.0, _near(over, 0.015)), (low, 1.0, _near(low, 0.01)), (hold, -1.0, _after(4)),
                   (up, -1.0, _after(1000))]
    return phases


def _site(env, name):
    return np.array(env.sim.data.site_xpos[env.sim.model.site_name2id(name)])


def expert_lift(env, rng):
    return Waypoints(_pick_phases(lambda env, obs: np.asarray(obs["cube_pos"]) + [0.0, 0.0, -0.005],
                                  lift_z=0.8 + 0.25), 0.0, rng)


def expert_stack(env, rng):
    return Waypoints(_pick_phases(lambda env, obs: np.asarray(obs["cubeA_pos"]) + [0.0, 0.0, -0.005],
                                  carry=lambda env, obs: obs["cubeB_pos"],
                                  place_z=lambda env, obs: obs["cubeB_pos"][2] + 0.055, lift_z=0.95), 0.05, rng)


def expert_can(env, rng):
    target = env.target_bin_placements[env.object_to_id["can"]]
    return Waypoints(_pick_phases(lambda env, obs: np.asarray(obs["Can_pos"]) + [0.0, 0.0, 0.01],
                                  carry=lambda env, obs: target,
                                  place_z=lambda env, obs: target[2] + 0.12, lift_z=1.05), 0.05, rng)


def expert_square(env, rng):
    handle = env.nuts[0].important_sites["handle"]
    return Waypoints(_pick_phases(lambda env, obs: _site(env, handle), lift_z=1.0), 0.1, rng)


def expert_door(env, rng):
    handle = lambda env, obs, eef: np.asarray(obs["handle_pos"])  # noqa: E731
    # from above the handle (the hand would hit it from the side), close on it, press it down, pull
    front = lambda env, obs, eef: np.asarray(obs["handle_pos"]) + [0.0, 0.02, 0.1]  # noqa: E731
    down = lambda env, obs, eef: eef + [0.0, 0.0, -0.05]  # noqa: E731
    pull = lambda env, obs, eef: eef + [-0.03, 0.05, 0.0]  # noqa: E731
    phases = [(front, -1.0, _near(front, 0.015)), (handle, -1.0, _near(handle, 0.01)),
              (handle, 1.0, _after(6)), (down, 1.0, _after(8)), (pull, 1.0, _after(1000))]
    return Waypoints(phases, 0.1, rng)


# name -> (robosuite env, scripted actions, demos, max steps, steps kept after success, seed, only successes,
#          validation ratio for split_train_val.py)
TASKS = {
    "lift": ("Lift", expert_lift, 3, 60, 5, 0, True, 0.34),
    "can": ("PickPlaceCan", expert_can, 3, 60, 3, 1, False, 0.34),
    "square": ("NutAssemblySquare", expert_square, 2, 40, 3, 2, False, 0.5),
    "stack": ("Stack", expert_stack, 3, 60, 3, 3, False, 0.34),
    "door": ("Door", expert_door, 2, 55, 3, 4, False, 0.5),
}
# dataset_states_to_obs.py calls env.reward() with no action; robosuite 1.4.1's Stack.reward(self, action)
# has no default, so robomimic 0.3 cannot extract observations for Stack
RAW_ONLY = {"stack": "TypeError: Stack.reward() missing 1 required positional argument: 'action'"}
# the Lift image file: agentview at 84x84 with robomimic's --compress (gzip); uncompressed it is ~6 MB
IMAGE_ARGS = ["--camera_names", "agentview", "--camera_height", "84", "--camera_width", "84", "--compress"]


# ----------------------------------------------------------------------------------------------
# recording (robosuite's DataCollectionWrapper) and gathering (robosuite's demo.hdf5)
# ----------------------------------------------------------------------------------------------

def record(env_name: str, expert, demos: int, max_steps: int, after_success: int, seed: int, only_success: bool,
           directory: Path) -> dict[str, list[np.ndarray]]:
    """Record episodes with DataCollectionWrapper into ``directory`` until ``demos`` are kept (any episode,
    or only successful ones); returns the actions given in each episode folder the wrapper made."""
    import robosuite
    from robosuite.wrappers import DataCollectionWrapper

    np.random.seed(seed)  # robosuite places the objects with numpy's global RNG
    env = DataCollectionWrapper(robosuite.make(env_name, **ENV_KWARGS), str(directory))
    rng = np.random.default_rng(seed)
    actions: dict[str, list[np.ndarray]] = {}
    kept, attempts = 0, 0
    try:
        while kept < demos:
            attempts += 1
            if attempts > 5 * demos + 5:
                raise RuntimeError(f"{env_name}: {kept} successful episodes in {attempts - 1} attempts")
            obs = env.reset()
            act = expert(env.env, rng)
            given, left, success = [], None, False
            for _ in range(max_steps):
                u = act(env.env, obs)
                obs, _, _, _ = env.step(u)
                given.append(np.array(u))
                success = success or bool(env.env._check_success())
                if success and left is None:
                    left = after_success
                if left is not None:
                    left -= 1
                    if left <= 0:
                        break
            actions[os.path.basename(env.ep_directory)] = given
            kept += bool(success or not only_success)
            print(f"  {env_name} episode {attempts}: {len(given)} steps, success {success}", flush=True)
    finally:
        env.close()  # flushes the last episode
    return actions


def gather_demonstrations_as_hdf5(directory, out_dir, env_info, actions_by_episode, keep_unsuccessful):
    """robosuite 1.4.1's ``gather_demonstrations_as_hdf5`` (scripts/collect_human_demonstrations.py)
    line for line, with three differences: the actions come from the recorder (``actions_by_episode``,
    the very arrays DataCollectionWrapper pickled into ``action_infos``; that member is never unpickled
    here, the npz files are opened with ``allow_pickle=False``), episode folders are taken in sorted
    (time) order rather than ``os.listdir``'s, and ``keep_unsuccessful`` keeps failed episodes too."""
    import robosuite as suite

    hdf5_path = os.path.join(out_dir, "demo.hdf5")
    f = h5py.File(hdf5_path, "w")

    # store some metadata in the attributes of one group
    grp = f.create_group("data")

    num_eps = 0
    env_name = None  # will get populated at some point

    for ep_directory in sorted(os.listdir(directory)):

        state_paths = os.path.join(directory, ep_directory, "state_*.npz")
        states = []
        success = False

        for state_file in sorted(glob(state_paths)):
            with np.load(state_file, allow_pickle=False) as dic:
                env_name = str(dic["env"])
                states.extend(dic["states"])
                success = success or bool(dic["successful"])
        actions = list(actions_by_episode[ep_directory])

        if len(states) == 0:
            continue

        # Add only the successful demonstration to dataset
        if success or keep_unsuccessful:
            # Delete the last state. This is because when the DataCollector wrapper
            # recorded the states and actions, the states were recorded AFTER playing that action,
            # so we end up with an extra state at the end.
            del states[-1]
            assert len(states) == len(actions)

            num_eps += 1
            ep_data_grp = grp.create_group("demo_{}".format(num_eps))

            # store model xml as an attribute
            xml_path = os.path.join(directory, ep_directory, "model.xml")
            with open(xml_path, "r") as fx:
                xml_str = fx.read()
            ep_data_grp.attrs["model_file"] = xml_str

            # write datasets for states and actions
            ep_data_grp.create_dataset("states", data=np.array(states))
            ep_data_grp.create_dataset("actions", data=np.array(actions))

    # write dataset attributes (metadata)
    now = datetime.datetime.now()
    grp.attrs["date"] = "{}-{}-{}".format(now.month, now.day, now.year)
    grp.attrs["time"] = "{}:{}:{}".format(now.hour, now.minute, now.second)
    grp.attrs["repository_version"] = suite.__version__
    grp.attrs["env"] = env_name
    grp.attrs["env_info"] = env_info

    f.close()


def collect_env_info(env_name: str) -> dict:
    """The ``config`` that robosuite 1.4.1's collect_human_demonstrations.py dumps as ``env_info`` when run
    with its defaults (``--robots`` defaults to the string "Panda", ``--controller`` to OSC_POSE)."""
    from robosuite import load_controller_config

    return {"env_name": env_name, "robots": "Panda",
            "controller_configs": load_controller_config(default_controller="OSC_POSE")}


def robomimic(script: str, src: Path, *args: str, cwd: Path, quiet: bool = False) -> None:
    """Run one of robomimic's scripts by its path, as its docs do."""
    cmd = [sys.executable, str(src / "robomimic" / "scripts" / script), *args]
    print("+", " ".join(cmd), flush=True)
    out = subprocess.run(cmd, cwd=cwd, env=os.environ.copy(), capture_output=True, text=True)
    if out.returncode != 0:
        if not quiet:
            sys.stderr.write(out.stdout[-4000:] + out.stderr[-4000:])
        last = out.stderr.strip().splitlines()[-1] if out.stderr.strip() else ""
        raise RuntimeError(f"{script} failed ({out.returncode}): {last}")


def check_versions(src: Path) -> None:
    import mujoco
    import robosuite

    import robomimic as rm

    problems = []
    if robosuite.__version__ != "1.4.1":
        problems.append(f"robosuite {robosuite.__version__} (need 1.4.1)")
    if not mujoco.__version__.startswith("2.3."):
        problems.append(f"mujoco {mujoco.__version__} (need 2.3.x)")
    if rm.__version__ != "0.3.0":
        problems.append(f"robomimic {rm.__version__} (need 0.3.0)")
    if not (src / "robomimic" / "scripts" / "dataset_states_to_obs.py").is_file():
        problems.append(f"no robomimic source at {src}")
    if problems:
        raise SystemExit("wrong environment: " + "; ".join(problems))


def make_task(name: str, out: Path, work: Path, src: Path) -> list[Path]:
    env_name, expert, demos, max_steps, after, seed, only_success, ratio = TASKS[name]
    raw, gathered = work / name / "raw", work / name / "hdf5"
    gathered.mkdir(parents=True, exist_ok=True)
    actions = record(env_name, expert, demos, max_steps, after, seed, only_success, raw)
    gather_demonstrations_as_hdf5(str(raw), str(gathered), json.dumps(ENV_KWARGS), actions,
                                  keep_unsuccessful=not only_success)
    demo = gathered / "demo.hdf5"
    dest = out / name
    dest.mkdir(parents=True, exist_ok=True)
    written = []
    if name == "lift":
        # robosuite's native file for the same episodes, with the env_info collect_human_demonstrations.py
        # stores (its default --robots is the string "Panda", its controller robosuite 1.4.1's OSC_POSE json)
        native = work / name / "native"
        native.mkdir(exist_ok=True)
        gather_demonstrations_as_hdf5(str(raw), str(native), json.dumps(collect_env_info(env_name)), actions,
                                      keep_unsuccessful=False)
        shutil.copy(native / "demo.hdf5", dest / "demo.hdf5")
        written.append(dest / "demo.hdf5")
    robomimic("conversion/convert_robosuite.py", src, "--dataset", str(demo), cwd=gathered)
    robomimic("split_train_val.py", src, "--dataset", str(demo), "--ratio", str(ratio), cwd=gathered)
    outputs = []
    if name in RAW_ONLY:  # robomimic's own "raw" file is as far as robomimic's tools get for this task
        shutil.copy(demo, gathered / "demo_v141.hdf5")
        outputs.append("demo_v141.hdf5")
        try:
            robomimic("dataset_states_to_obs.py", src, "--dataset", str(demo), "--output_name", "low_dim_v141.hdf5",
                      "--done_mode", "2", cwd=gathered, quiet=True)
        except RuntimeError as exc:
            print(f"{name}: {exc} (expected: {RAW_ONLY[name]})", flush=True)
        else:
            raise RuntimeError(f"{name}: dataset_states_to_obs.py now works; drop it from RAW_ONLY")
    else:
        robomimic("dataset_states_to_obs.py", src, "--dataset", str(demo), "--output_name", "low_dim_v141.hdf5",
                  "--done_mode", "2", cwd=gathered)
        outputs.append("low_dim_v141.hdf5")
    if name == "lift":
        robomimic("dataset_states_to_obs.py", src, "--dataset", str(demo), "--output_name", "image_v141.hdf5",
                  "--done_mode", "2", *IMAGE_ARGS, cwd=gathered)
        shutil.copy(demo, gathered / "demo_v141.hdf5")
        outputs += ["demo_v141.hdf5", "image_v141.hdf5"]
    for fname in outputs:
        shutil.copy(gathered / fname, dest / fname)
        written.append(dest / fname)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "tests" / "data" / "robomimic")
    parser.add_argument("--robomimic-src", type=Path, default=Path("/tmp/rs14/src/robomimic"),
                        help="robomimic 0.3.0 source tree installed with pip install -e")
    parser.add_argument("--work", type=Path, default=None, help="scratch folder (default: a temporary one)")
    parser.add_argument("--keep-work", action="store_true")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    args = parser.parse_args(argv)
    check_versions(args.robomimic_src)
    work = args.work or Path(tempfile.mkdtemp(prefix="rs14_fixtures_"))
    try:
        for name in args.tasks:
            if (work / name).exists():
                shutil.rmtree(work / name)
            for path in make_task(name, args.out, work, args.robomimic_src):
                print(f"{path}: {path.stat().st_size} bytes", flush=True)
    finally:
        if not args.keep_work and args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
