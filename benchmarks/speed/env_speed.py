"""Simulation and rendering speed of every gcl.envs task.

Prints, per task: control steps/s without rendering (random actions inside the bounds, resets
every T steps), and frames/s for each camera at 64x64 and 128x128 with MuJoCo's default visual
settings (4x MSAA, 4096 shadow map, collision geoms drawn, shadows/reflections/skybox on) and
with the fast settings ``gcl.render`` uses (robosuite tasks: with visual meshes, and with the
simple drawing of collision geoms that they use by default). Also the batched nav2d dynamics rate.
Writes the figures to benchmarks/results/env_speed.json (gitignored).

    .venv/bin/python benchmarks/speed/env_speed.py [--tasks nav2d,reach_visual] [--steps 200] [--frames 30]
                                             [--experts]

``--experts`` also rolls the expert out (seed 0, demo noise) on all 8 conditions of each task and
prints its success rate, mean final distance, mean true cost and seconds per rollout.

``--dataset-reset N`` also prices the full reset of a task built from demos (issue 30): on a
2-demo robomimic Lift file made by scripts/make_robomimic_lift.py, the reset every episode gets
(``RobosuiteDatasetTask.restore``) against the previous one (robosuite reset only on a new model
XML, else the demo's state set over the last episode's leftovers), side by side in this run, N
resets each, on one condition again and again and alternating two conditions (a new XML each
time), beside the cost of the episode's T steps.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (sets MUJOCO_GL=osmesa before mujoco is imported)

import mujoco
import numpy as np
from tqdm import tqdm

from gcl.envs import TASKS, get_task, rollout
from gcl.render import CameraRenderer


def steps_per_second(task, steps: int, rng: np.random.Generator) -> float:
    """Env steps/s (reset every horizon), actions uniform in 30 % of the bounds."""
    env = task.make_env(task.conditions("train")[0])
    env.reset()
    lo, hi = task.action_low * 0.3, task.action_high * 0.3
    U = rng.uniform(lo, hi, size=(steps, task.dU))
    t0 = time.perf_counter()
    for i in range(steps):
        if i % task.horizon == task.horizon - 1:
            env.reset()
        else:
            env.step(U[i])
    dt = time.perf_counter() - t0
    env.close()
    return steps / dt


def _model_data(env):
    if hasattr(env, "model") and hasattr(env, "data"):
        return env.model, env.data
    return env.sim.model, env.sim.data


def frames_per_second(task, camera: str, size: int, setting: str, frames: int) -> float:
    """Frames/s of one camera at size x size (the arm moved between frames).

    ``setting``: "default" (MuJoCo's visual defaults, every geom group drawn), "fast" (the fast
    settings; robosuite: visual meshes), "fast+simple" (robosuite: collision geoms drawn, the
    tasks' default).
    """
    env = task.make_env(task.conditions("train")[0])
    env.reset()
    model, data = _model_data(env)
    saved = (model.vis.quality.offsamples, model.vis.quality.shadowsize)
    robosuite = hasattr(env, "sim")
    if setting == "default":
        blank = mujoco.MjModel.from_xml_string("<mujoco/>")
        model.vis.quality.offsamples = blank.vis.quality.offsamples
        model.vis.quality.shadowsize = blank.vis.quality.shadowsize
        renderer = CameraRenderer(model, data, fast=False)
    elif robosuite:
        renderer = CameraRenderer(model, data, fast=True, hide_groups=(0,) if setting == "fast" else (1,))
        if setting == "fast+simple":
            env.sim._recolour_collision_geoms()
    else:
        renderer = CameraRenderer(model, data, fast=True)
    u = task.action_high * 0.2
    renderer.render(camera, size, size)
    render_time = 0.0
    for _ in range(frames):
        env.step(u)
        r0 = time.perf_counter()
        renderer.render(camera, size, size)
        render_time += time.perf_counter() - r0
    renderer.close()
    model.vis.quality.offsamples, model.vis.quality.shadowsize = saved
    env.close()
    return frames / render_time


def expert_quality(task, seed: int = 0) -> dict[str, float]:
    """The expert on every train and test condition: success rate, final distance, true cost."""
    rng = np.random.default_rng(seed)
    ok, dist, cost = [], [], []
    t0 = time.perf_counter()
    conds = task.conditions("train") + task.conditions("test")
    for cond in conds:
        r = rollout(task, cond, task.expert(cond, rng), rng=rng)
        ok.append(bool(task.success(r.X, cond)[0]))
        dist.append(float(task.final_distance(r.X, cond)[0]))
        cost.append(float(task.true_cost(r.X, r.U, cond).sum()))
    return {"success_rate": float(np.mean(ok)), "final_distance": float(np.mean(dist)),
            "true_cost": float(np.mean(cost)), "s_per_rollout": (time.perf_counter() - t0) / len(conds)}


def previous_restore(task, condition) -> dict:
    """The reset before issue 30, for comparison: robosuite's reset only when the model XML changes,
    else the demo's state set over what the last episode left (gripper, controllers, buffers)."""
    from gcl.envs.robosuite_common import isolated_global_rng

    env = task.robosuite()
    xml = (task.root / condition.params["model_file"]).read_text() if condition.params.get("model_file") else None
    with isolated_global_rng(0):
        if xml is not None and xml != task._loaded_xml:
            env.reset()
            env.reset_from_xml_string(env.edit_model_xml(xml))
            env.sim.reset()
            task._loaded_xml = xml
    env.sim.set_state_from_flattened(np.asarray(condition.params["initial_state"], dtype=np.float64))
    env.sim.forward()
    return env._get_observations(force_update=True)


def _dataset_task(folder: Path):
    """A task built from a fresh 2-demo robomimic Lift file (no images): what ``train`` builds."""
    from gcl.pipelines import stages
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.dataset_task import build_dataset_task, dataset_source
    from gcl.pipelines.lift_file import make_lift_file

    make_lift_file(folder / "lift.hdf5", demos=2, valid=0, seed=0, images=False)
    stages.ingest(stage_settings("ingest", {}), folder / "ds", source=folder / "lift.hdf5")
    ds = folder / "ds"
    return build_dataset_task(ds, dataset_source(ds), (), None, folder / "task" / "models").task


def dataset_reset_cost(resets: int, rng: np.random.Generator) -> dict[str, float]:
    """Seconds per reset, full and previous, interleaved so load changes hit both alike; and per
    episode step (T steps after each reset of the first timing, random actions)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        task = _dataset_task(Path(tmp))
        conds = task.conditions("train")
        times = {"full same": 0.0, "previous same": 0.0, "full alternating": 0.0, "previous alternating": 0.0}
        steps_time, steps = 0.0, 0
        for i in range(resets):
            for kind, restore in (("full", task.restore), ("previous", lambda c: previous_restore(task, c))):
                restore(conds[0])  # untimed: its model loaded and reset once (a new sim's first reset is slower)
                t0 = time.perf_counter()
                restore(conds[0])
                times[f"{kind} same"] += time.perf_counter() - t0
                for cond in conds[1:] + conds[:1]:  # a new model XML at every reset
                    t0 = time.perf_counter()
                    restore(cond)
                    times[f"{kind} alternating"] += time.perf_counter() - t0
            env = task.make_env(conds[0])
            env.reset()
            t0 = time.perf_counter()
            for u in rng.uniform(-0.3, 0.3, size=(task.horizon, task.dU)):
                env.step(u)
            steps_time, steps = steps_time + time.perf_counter() - t0, steps + task.horizon
        task.close()
    out = {"T": task.horizon, "step_s": steps_time / steps}
    out |= {f"{k} s": v / (resets * (1 if k.endswith("same") else len(conds))) for k, v in times.items()}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--experts", action="store_true", help="also measure the experts on all conditions")
    parser.add_argument("--dataset-reset", type=int, default=0, metavar="N",
                        help="also time N full resets of a task built from demos against the previous reset")
    parser.add_argument("--out", default=str(Path(__file__).parents[1] / "results" / "env_speed.json"))
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    results: dict = {"load_before": os.getloadavg(), "tasks": {}}
    names = [n for n in args.tasks.split(",") if n]
    for name in tqdm(names, desc="tasks", file=sys.stderr):
        task = get_task(name)
        t0 = time.perf_counter()
        task.make_env(task.conditions("train")[0]).reset()  # builds robosuite envs once
        entry: dict = {"build_s": time.perf_counter() - t0,
                       "steps_per_s": steps_per_second(task, args.steps, rng), "frames_per_s": {}}
        settings = ("default", "fast") + (("fast+simple",) if hasattr(task, "render_style") else ())
        for cam in task.cameras:
            for size in (64, 128):
                for setting in settings:
                    key = f"{cam} {size}x{size} {setting}"
                    entry["frames_per_s"][key] = frames_per_second(task, cam, size, setting, args.frames)
        if name == "nav2d":
            X, U = rng.normal(size=(1000, 4)), rng.normal(size=(1000, 2))
            t0 = time.perf_counter()
            for _ in range(100):
                X = task.dynamics(X, U)
            entry["batched_steps_per_s (N=1000)"] = 1000 * 100 / (time.perf_counter() - t0)
        if args.experts:
            entry["expert"] = expert_quality(task)
        results["tasks"][name] = entry
    if args.dataset_reset:
        results["dataset_reset"] = dataset_reset_cost(args.dataset_reset, rng)
    results["load_after"] = os.getloadavg()
    print(f"load average before {results['load_before'][0]:.2f}, after {results['load_after'][0]:.2f} "
          f"(1 min), {os.cpu_count()} CPUs")
    for name, e in results["tasks"].items():
        print(f"{name:13s} build {e['build_s']:.2f} s   steps/s (no render) {e['steps_per_s']:.0f}")
        if "batched_steps_per_s (N=1000)" in e:
            print(f"{'':13s} batched dynamics, N=1000: {e['batched_steps_per_s (N=1000)']:.3g} steps/s")
        for key, fps in e["frames_per_s"].items():
            print(f"{'':13s} {key:32s} {fps:8.1f} frames/s")
        if "expert" in e:
            q = e["expert"]
            print(f"{'':13s} expert on 8 conditions: success {q['success_rate']:.0%}, final distance "
                  f"{q['final_distance']:.4f}, true cost {q['true_cost']:.4g}, {q['s_per_rollout']:.2f} s/rollout")
    if "dataset_reset" in results:
        r = results["dataset_reset"]
        for case in ("same", "alternating"):
            full, prev = r[f"full {case} s"], r[f"previous {case} s"]
            print(f"{'dataset:Lift':13s} reset per episode ({case} condition{'s' if case == 'alternating' else ''}): "
                  f"full {1e3 * full:.2f} ms, previous {1e3 * prev:.2f} ms, ratio {full / prev:.2f}; "
                  f"the episode's {r['T']} steps {1e3 * r['T'] * r['step_s']:.0f} ms "
                  f"(the full reset adds {100 * (full - prev) / (r['T'] * r['step_s'] + prev):+.1f} %)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(results, indent=2))
    tmp.replace(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
