"""Rollout speed of the robosuite tasks (issue 32), side by side in one process:

1. control steps/s of lift and reach_visual on the project's path (the task env's own ``step``:
   :class:`gcl.envs.fast_osc.FastOSCStep`), robosuite's ``env.step`` on the same sim, and raw
   ``mujoco.mj_step`` × substeps on the same model (physics alone, no controller), the same
   actions for all three, interleaved round by round so that the machine's load hits all alike;
   ratios fast/robosuite and raw/fast;
2. the wall time of lift train iterations (2 conditions × M rollouts, features none) with the fast
   path and with robosuite's (``GCL_ROBOSUITE_STEP=robosuite``), alternated, each run's results
   checked bit-identical to the other's.

Writes benchmarks/results/rollout_speed.json (gitignored); lift demos under
benchmarks/results/rollout_speed_data/ (made once, then reused).

    .venv/bin/python benchmarks/speed/rollout_speed.py [--rounds 5] [--episodes 2] [--iterations 2]
                                                       [--samples 5] [--no-train]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import gcl  # noqa: F401  (OSMesa, one BLAS thread)

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import same_run  # noqa: E402

import mujoco
import numpy as np

from gcl.envs.fast_osc import STEP_ENV_VAR

RESULTS = Path(__file__).resolve().parents[1] / "results"
DATA = RESULTS / "rollout_speed_data"


def step_rates(task, rounds: int, episodes: int, rng: np.random.Generator) -> dict:
    """Steps/s of the three paths on ``task``: per round, ``episodes`` episodes of T random actions
    (30 % of the bounds) on each, from the same reset."""
    sim = task.sim()
    assert sim.step_path == "fast", sim.step_path
    condition = task.conditions("train")[0]
    env = task.make_env(condition)
    substeps = int(sim.env.control_timestep / sim.env.model_timestep)
    U = rng.uniform(task.action_low * 0.3, task.action_high * 0.3, size=(rounds, episodes, task.horizon, task.dU))
    env.reset()
    for u in U[0, 0]:  # untimed: the compiled kernel loaded, the caches warm
        env.step(u)
    seconds = {"fast": 0.0, "robosuite": 0.0, "raw": 0.0}
    for r in range(rounds):
        for path in seconds:
            for e in range(episodes):
                env.reset()
                actions = [env._controller_action(task.check_action(u)) for u in U[r, e]]
                t0 = time.perf_counter()
                if path == "fast":
                    for u in U[r, e]:
                        env.step(u)
                elif path == "robosuite":
                    for a in actions:
                        sim.env.step(a)
                else:
                    for _ in actions:
                        for _ in range(substeps):
                            mujoco.mj_step(sim.model, sim.data)
                seconds[path] += time.perf_counter() - t0
    env.close()
    steps = rounds * episodes * task.horizon
    rates = {k: steps / v for k, v in seconds.items()}
    return {"steps": steps, "substeps": substeps, "steps_per_s": rates,
            "fast_over_robosuite": rates["fast"] / rates["robosuite"], "raw_over_fast": rates["raw"] / rates["fast"],
            "raw_over_robosuite": rates["raw"] / rates["robosuite"]}


def lift_demos() -> Path:
    from gcl.pipelines.generate import generate_demos

    demos = DATA / "lift_demos"
    if not demos.exists():
        generate_demos("lift", 2, demos, seed=0, image_size=(64, 64))
    return demos


def timed_train(path: str, iterations: int, samples: int, demos: Path) -> dict:
    """One lift train run on ``path`` (``fast`` or ``robosuite``): wall time per iteration."""
    from gcl.envs import get_task
    from gcl.pipelines.stages import train_settings
    from gcl.pipelines.trainer import train

    os.environ[STEP_ENV_VAR] = path
    get_task.cache_clear()  # a new task, so a new sim that reads the setting
    raw = {"task": "lift", "conditions": [0, 1], "iterations": iterations, "samples_per_iter": samples,
           "ioc_steps": 100, "init": {"source": "demo"}, "seed": 0, "workers": 1}
    work = DATA / f"run_{path}"
    if work.exists():
        shutil.rmtree(work)
    marks: list[float] = []
    t0 = time.perf_counter()
    train(train_settings(raw, demos), demos, None, work, callbacks=[lambda alg, rec: marks.append(time.perf_counter())])
    assert get_task("lift").sim().step_path == path
    get_task("lift").close()
    os.environ.pop(STEP_ENV_VAR, None)
    get_task.cache_clear()
    steps = [b - a for a, b in zip([t0, *marks], marks)]
    return {"path": path, "wall_s": marks[-1] - t0, "iteration_s": steps, "run": str(work)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds of the step-rate timing")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per path and round")
    parser.add_argument("--iterations", type=int, default=2, help="lift train iterations per run")
    parser.add_argument("--samples", type=int, default=5, help="rollouts M per condition and iteration")
    parser.add_argument("--no-train", action="store_true", help="skip the lift train iterations")
    args = parser.parse_args()
    from gcl.envs import get_task

    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}", file=sys.stderr)
    rng = np.random.default_rng(0)
    rates = {}
    for name in ("lift", "reach_visual"):
        rates[name] = step_rates(get_task(name), args.rounds, args.episodes, rng)
        get_task(name).close()
    get_task.cache_clear()
    print(f"\ncontrol steps/s ({args.rounds} rounds x {args.episodes} episodes per path, interleaved)")
    print(f"{'task':13s} {'fast':>7s} {'robosuite':>9s} {'raw mj_step':>11s}   fast/robosuite  raw/fast  raw/robosuite")
    for name, r in rates.items():
        s = r["steps_per_s"]
        print(f"{name:13s} {s['fast']:7.0f} {s['robosuite']:9.0f} {s['raw']:11.0f}   {r['fast_over_robosuite']:14.2f}"
              f"  {r['raw_over_fast']:8.2f}  {r['raw_over_robosuite']:13.2f}")
    runs = []
    if not args.no_train:
        demos = lift_demos()
        for path in ("fast", "robosuite"):
            runs.append(timed_train(path, args.iterations, args.samples, demos))
        identical = same_run(runs[0]["run"], runs[1]["run"])
        print(f"\nlift train, 2 conditions x {args.samples} rollouts, {args.iterations} iterations, 1 worker "
              f"(results identical: {identical})")
        for r in runs:
            its = ", ".join(f"{s:.1f}" for s in r["iteration_s"])
            print(f"{r['path']:10s} wall {r['wall_s']:6.1f} s   per iteration {its} s")
        print(f"ratio fast/robosuite: wall x{runs[0]['wall_s'] / runs[1]['wall_s']:.2f}, last iteration "
              f"x{runs[0]['iteration_s'][-1] / runs[1]['iteration_s'][-1]:.2f}")
        for r in runs:
            r["identical"] = identical
    after = os.getloadavg()
    print(f"load average after {after[0]:.2f}", file=sys.stderr)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "rollout_speed.json").write_text(json.dumps(
        {"load_average": load, "load_after": after, "cores": os.cpu_count(), "steps": rates, "train": runs}, indent=2))


if __name__ == "__main__":
    main()
