"""Building a robosuite env, side by side in one process: robosuite's own build, which compiles a
robot-only MjModel of the arm (``RobotModel.set_mujoco_model``), against the build with that compile
deferred to the model's first read (``gcl.robosuite_compat.defer_robot_only_models``, what every
env of this project gets).

Per round and mode: build the task's robosuite env (``robosuite.make`` with the task's own
arguments, no renderer), reset it and step it ``--steps`` times with the same actions; the modes
alternate round by round so that the machine's load hits both alike. Prints the median seconds per
build and their ratio, and checks that both modes give the same MuJoCo states. A process's first
build also reads and decodes every mesh (whichever compile comes first pays it), so ``--cold N``
times that too: the first build of N fresh processes per mode, alternating.

    .venv/bin/python benchmarks/speed/env_build.py [--task lift] [--rounds 5] [--steps 20] [--cold 3]

Writes benchmarks/results/env_build.json (gitignored).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (OSMesa, one BLAS thread)

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import provenance  # noqa: E402

import numpy as np  # noqa: E402

RESULTS = Path(__file__).resolve().parents[1] / "results"


def build_and_step(make, steps: int) -> tuple[float, np.ndarray]:
    """(seconds to build and reset, the MuJoCo state after ``steps`` steps of the same actions)."""
    from gcl.envs.robosuite_common import isolated_global_rng

    t0 = time.perf_counter()
    env = make()
    with isolated_global_rng(0):  # robosuite's reset draws the object placement from np.random
        env.reset()
    seconds = time.perf_counter() - t0
    for u in np.random.default_rng(0).uniform(-0.3, 0.3, size=(steps, env.action_dim)):
        env.step(u)
    state = env.sim.get_state().flatten()
    env.close()
    return seconds, state


def first_build(task_name: str, mode: str) -> float:
    """Seconds of this process's first build of the task's env, with robosuite's compile or deferred."""
    from gcl.envs import get_task
    from gcl.robosuite_compat import import_robosuite

    import_robosuite()
    from robosuite.models.robots.robot_model import RobotModel

    if mode == "robosuite":
        RobotModel.set_mujoco_model = RobotModel._gcl_eager_set_mujoco_model
    task = get_task(task_name)
    t0 = time.perf_counter()
    task.new_robosuite_env()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="lift", choices=("lift", "reach_visual"))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--cold", type=int, default=3, help="fresh processes per mode timing their first build")
    ap.add_argument("--one", choices=("robosuite", "deferred"), help=argparse.SUPPRESS)  # a --cold process
    args = ap.parse_args()
    if args.one:
        print(first_build(args.task, args.one))
        return
    from gcl.envs import get_task
    from gcl.robosuite_compat import import_robosuite

    import_robosuite()
    from robosuite.models.robots.robot_model import RobotModel

    task = get_task(args.task)
    make = task.new_robosuite_env  # the task's own robosuite arguments
    deferred, eager = RobotModel.set_mujoco_model, RobotModel._gcl_eager_set_mujoco_model

    times, states = {"robosuite": [], "deferred": []}, {"robosuite": [], "deferred": []}
    for r in range(args.rounds + 1):
        for mode in (("robosuite", "deferred") if r % 2 == 0 else ("deferred", "robosuite")):
            RobotModel.set_mujoco_model = eager if mode == "robosuite" else deferred
            seconds, state = build_and_step(make, args.steps)
            if r:  # round 0 is a warm-up (imports, caches)
                times[mode].append(seconds)
                states[mode].append(state)
    RobotModel.set_mujoco_model = deferred
    cold = {"robosuite": [], "deferred": []}
    for r in range(args.cold):
        for mode in (("robosuite", "deferred") if r % 2 == 0 else ("deferred", "robosuite")):
            run = subprocess.run([sys.executable, __file__, "--task", args.task, "--one", mode], check=True,
                                 capture_output=True, text=True)
            cold[mode].append(float(run.stdout.split()[-1]))
    same = all(np.array_equal(a, b) for a, b in zip(states["robosuite"], states["deferred"], strict=True))
    median = {m: float(np.median(t)) for m, t in times.items()}
    out = {**provenance(), "task": args.task, "rounds": args.rounds, "steps": args.steps,
           "load_average": list(os.getloadavg()), "median_build_seconds": median,
           "robosuite_over_deferred": median["robosuite"] / median["deferred"], "same_states": same,
           "cold_first_build_seconds": cold,
           "cold_robosuite_over_deferred": (float(np.median(cold["robosuite"])) / float(np.median(cold["deferred"]))
                                            if args.cold else None)}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "env_build.json").write_text(json.dumps(out, indent=1))
    for mode, t in median.items():
        print(f"{mode:9s} build + reset {t:.3f} s (median of {args.rounds})")
    if args.cold:
        print(f"first build of a fresh process (median of {args.cold}): robosuite {np.median(cold['robosuite']):.3f} s, "
              f"deferred {np.median(cold['deferred']):.3f} s, x{out['cold_robosuite_over_deferred']:.2f}")
    print(f"robosuite / deferred x{out['robosuite_over_deferred']:.2f}; same states: {same}; "
          f"load {out['load_average'][0]:.1f}")
    if not same:
        raise SystemExit("the two builds gave different states")


if __name__ == "__main__":
    main()
