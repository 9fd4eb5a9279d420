"""Condition switches of a dataset task, side by side in one process: each demo model XML kept in
an env of its own (``model_envs`` = ``MODEL_ENVS``, the default of a task without cameras) against
one env that reloads the model at every switch (``model_envs = 1``: a new sim and, with a camera, a
new render context; the default of a task with cameras, whose envs take about 0.4 GB each).

A Lift file of scripted demos in robomimic's schema (each demo its own model XML: the cube's size
differs), ingested, then its task built as ``train`` builds it. Per round and mode: one episode of T
steps on each training condition in turn (render the camera each step when the file has images),
timed apart as the restore (the switch) and the steps; the modes alternate round by round so that
the machine's load hits both alike. Prints seconds per switch and per episode for both modes and
their ratios, and checks that both modes give the same states.

    .venv/bin/python benchmarks/speed/dataset_models.py [--demos 5] [--rounds 3] [--images/--no-images]

Writes benchmarks/results/dataset_models.json (gitignored); the file and its dataset under
benchmarks/results/dataset_models_data/ (made once, then reused).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (OSMesa, one BLAS thread)

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import cached_stage, provenance  # noqa: E402

import numpy as np  # noqa: E402

RESULTS = Path(__file__).resolve().parents[1] / "results"
DATA = RESULTS / "dataset_models_data"


def build_task(demos: int, images: bool, models: int):
    """The dataset task of the (cached) Lift file, keeping ``models`` envs."""
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.dataset_task import build_dataset_task, dataset_source
    from gcl.pipelines.lift_file import make_lift_file

    DATA.mkdir(parents=True, exist_ok=True)
    source = DATA / f"lift_{demos}_{int(images)}.hdf5"
    if not source.is_file():
        make_lift_file(source, demos=demos, valid=1, seed=0, image_size=84, images=images, schema="robomimic")
    ds = cached_stage(stages.plan_ingest(stage_settings("ingest", {}), source), DATA)
    dtask = build_dataset_task(ds, dataset_source(ds), (), None, DATA / f"task_{demos}_{int(images)}" / "models")
    dtask.task.model_envs = models
    return dtask.task


def episode(task, condition, U: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(seconds of the restore, seconds of the steps, the last MuJoCo state) of one episode."""
    t0 = time.perf_counter()
    env = task.make_env(condition)
    env.reset()
    t1 = time.perf_counter()
    for u in U:
        env.step(u)
        for camera in task.cameras:
            env.render(camera, 84, 84)
    t2 = time.perf_counter()
    state = task.robosuite().sim.get_state().flatten()
    env.close()
    return t1 - t0, t2 - t1, state


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=5, help="demos in the file (the last one the valid mask)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--images", action=argparse.BooleanOptionalAction, default=True,
                    help="a file with agentview frames: its task renders the camera at each step")
    args = ap.parse_args()
    from gcl.envs import robosuite_dataset

    default = robosuite_dataset.MODEL_ENVS
    tasks = {"kept": build_task(args.demos, args.images, default), "reload": build_task(args.demos, args.images, 1)}
    conditions = tasks["kept"].conditions("train")
    rng = np.random.default_rng(0)
    U = rng.uniform(-0.3, 0.3, size=(args.rounds, len(conditions), tasks["kept"].horizon - 1, 7))
    times = {mode: {"switch": [], "steps": []} for mode in tasks}
    states = {mode: [] for mode in tasks}
    for task in tasks.values():  # untimed: every model loaded once
        for c, cond in enumerate(conditions):
            episode(task, cond, U[0, c])
    for r in range(args.rounds):
        for mode in (("kept", "reload") if r % 2 == 0 else ("reload", "kept")):
            for c, cond in enumerate(conditions):
                switch, steps, state = episode(tasks[mode], cond, U[r, c])
                times[mode]["switch"].append(switch)
                times[mode]["steps"].append(steps)
                states[mode].append(state)
    same = all(np.array_equal(a, b) for a, b in zip(states["kept"], states["reload"], strict=True))
    mean = {m: {k: float(np.mean(v)) for k, v in t.items()} for m, t in times.items()}
    out = {**provenance(), "demos": args.demos, "images": args.images, "rounds": args.rounds,
           "switches_per_mode": len(times["kept"]["switch"]), "load_average": list(os.getloadavg()),
           "seconds": mean, "switch_reload_over_kept": mean["reload"]["switch"] / mean["kept"]["switch"],
           "episode_reload_over_kept": (mean["reload"]["switch"] + mean["reload"]["steps"])
           / (mean["kept"]["switch"] + mean["kept"]["steps"]), "same_states": same}
    for task in tasks.values():
        task.close()
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "dataset_models.json").write_text(json.dumps(out, indent=1))
    for mode in ("kept", "reload"):
        print(f"{mode:7s} switch {mean[mode]['switch']:.3f} s   episode steps {mean[mode]['steps']:.3f} s")
    print(f"switch reload/kept x{out['switch_reload_over_kept']:.1f}; whole episode x{out['episode_reload_over_kept']:.2f}; "
          f"same states: {same}; load {out['load_average'][0]:.1f}")
    if not same:
        raise SystemExit("the two modes gave different states")


if __name__ == "__main__":
    main()
