"""Evaluation of a GCL run (paper §6.1 Fig. 2, §6.2 Table 1): report.json, learning curves, videos.

Variants (:data:`VARIANTS`) scored on the chosen conditions, with the ground-truth cost the learner
never saw:

- ``initial``: the local controller q_0 the run started from, so improvement is visible;
- ``controller``: the learned local controllers q(u_t|z_t) ("GCL q(u_t|x_t)" in Table 1; for a test
  condition, the controller of the nearest training condition by initial state);
- ``reopt`` (``reoptimize``): controllers optimised from q_0 under the *learned* cost, fixed
  ("GCL reopt." in Table 1);
- ``global``: the run's global policy π_θ (guided policy search, or behaviour cloning's network), its
  mean action, on every condition as it is: no nearest-controller transfer.

Reports written before these names call ``controller`` (and a behaviour-cloning run's ``global``)
``policy``: :func:`canonical_variant` reads both.

``--conditions random`` draws ``count`` conditions from the task's distribution with ``seed``
(:meth:`gcl.envs.Task.random_conditions`), none of them a fixed train, val or test condition.
``--conditions train,random`` scores several splits in one report, a record per split and variant;
each condition's rollouts have their own random stream, so a split's records are those it gets alone.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gcl import config, files
from gcl.envs import Condition
from gcl.errors import UserError
from gcl.pipelines.config import EvalSettings
from gcl.algorithms.executor import Setup, open_executor
from gcl.algorithms.policy_step import new_local_controller, random_initial_controller, update_controller
from gcl.algorithms.robot_policy import RobotPolicy, policy_trajectory, sample_policy
from gcl.algorithms.rollouts import (initial_state, mean_scores, nearest_condition, sample_condition,
                                    sample_trajectory, score, Trajectory)
from gcl.pipelines.dataset_task import horizon_report
from gcl.pipelines.run_dir import TrainedRun, load_run
from gcl.plots import draw_pixels, plot_learning_curves, resize_nearest, with_inset
from gcl.policy import LinearGaussianController
from gcl.splits import EVAL_STREAMS, Split
from gcl.video import write_video

REPORT = "report.json"


@dataclass(frozen=True)
class Variant:
    """One thing eval scores on every condition: a record of report.json per split."""

    name: str
    help: str
    global_policy: bool = False  # π_θ's mean action, one rollout per condition (else a sampled controller)
    learned: bool = True  # trained on the run's IOC samples (its record counts them; q_0 saw none)
    optimised: bool = False  # a baseline's controller: its extra optimisation samples count too


# the variant registry, in the order that numbers each variant's rollout stream
VARIANTS: dict[str, Variant] = {v.name: v for v in (
    Variant("initial", "q_0, the local controller the run started from", learned=False),
    Variant("controller", "q_I, the learned local controller (of the nearest trained condition)", optimised=True),
    Variant("reopt", "local controllers optimised from q_0 under the learned cost, fixed (GCL reopt.)"),
    Variant("global", "π_θ's mean action on every condition as it is", global_policy=True, optimised=True),
)}


def canonical_variant(record: dict[str, Any]) -> str:
    """A report record's variant in today's names: ``policy`` in an older report is ``controller``, or
    ``global`` for a behaviour-cloning run (its one policy is the cloned π_θ)."""
    name = str(record["variant"])
    if name == "policy":
        return "global" if record.get("method") == "bc" else "controller"
    return name
RANDOM_VIDEOS = 2  # of many random conditions, videos of the first draws only


def _nearest_trained(run: TrainedRun, cond: Condition, starts: dict[int, np.ndarray]) -> int | None:
    """The trained condition whose initial state is nearest to ``cond``'s (itself when trained; None for
    a run without per-condition controllers, behaviour cloning)."""
    if not starts:
        return None
    if cond.split == run.split and cond.index in run.final:
        return cond.index
    return nearest_condition(initial_state(run.task, cond, run.features), starts)


def _initial(run: TrainedRun, cond: Condition, source: int) -> LinearGaussianController:
    """q_0 on ``cond``: the run's own, else random around cond's z_0 or the demo fit of ``source``."""
    if cond.split == run.split and cond.index in run.initial:
        return run.initial[cond.index]
    if run.settings.init.source == "random":
        return random_initial_controller(run.task, cond, run.settings.init, run.features)
    return run.initial[source]


def _reoptimize(run: TrainedRun, cond: Condition, source: int, settings: EvalSettings,
                rng: np.random.Generator) -> tuple[LinearGaussianController, int]:
    """Optimise a controller from q_0 under the learned cost of ``source`` (fixed), ``reopt_iterations`` steps."""
    train = run.settings
    pol = new_local_controller(cond, _initial(run, cond, source), train.traj_opt, train.dynamics_prior, train.seed)
    M = train.samples_per_iter
    for _ in range(settings.reopt_iterations):
        samples = sample_condition(run.task, cond, pol.controller, M, rng, run.features)
        update_controller(pol, run.costs[source], samples)
    return pol.controller, settings.reopt_iterations * M


def _score_variant(run: TrainedRun, cond: Condition, controller: LinearGaussianController, n: int,
                   rng: np.random.Generator) -> dict[str, float]:
    samples = sample_condition(run.task, cond, controller, n, rng, run.features)
    return score(run.task, cond, samples)


def _video(run: TrainedRun, cond: Condition, controller: LinearGaussianController | RobotPolicy, out: Path,
           rng: np.random.Generator) -> Path | None:
    """One rollout of ``controller`` (a controller, or the global policy's mean) on ``cond`` as mp4
    (:func:`_video_frames`); None for a task without cameras."""
    if not run.task.cameras:
        return None
    frames, _ = _video_frames(run, cond, controller, rng)
    return write_video(out / f"{cond.split}_{cond.index}.mp4", frames, run.task.fps)


def _video_frames(run: TrainedRun, cond: Condition, controller: LinearGaussianController | RobotPolicy,
                  rng: np.random.Generator) -> tuple[np.ndarray, Trajectory]:
    """The frames of one rollout for people and the rollout: the policy's camera rendered apart from
    the policy's own frames (:data:`gcl.envs.base.VIDEO_SIZE`, the simulator's full look), with the
    policy's input and its feature points in the top left corner on a vision run."""
    vision = run.features
    camera = vision.cameras[0] if vision is not None else run.task.cameras[0]
    if isinstance(controller, RobotPolicy):
        traj = policy_trajectory(run.task, cond, controller, None, video_camera=camera)
    else:
        traj = sample_trajectory(run.task, cond, controller, rng, vision, video_camera=camera)
    frames = traj.video
    if vision is not None:
        frames = with_inset(frames, _policy_input(vision, traj.frames, traj.points, frames.shape[1:3]))
    return frames, traj


_INSET_FRACTION = 1 / 3  # of the video's height: the policy's 64x64 input at twice its size
_POINT_OUTLINE = np.array([0, 0, 0], dtype=np.uint8)  # a point on a patch of its own colour stays visible


def _policy_input(vision: Any, frames: np.ndarray, points: np.ndarray, video_size: tuple[int, int]) -> np.ndarray:
    """The policy's frames (T, h, w, 3) of its first camera scaled to ``_INSET_FRACTION`` of the video's
    height (nearest neighbour), with that camera's tracked feature points f_t drawn: the tracker's
    points come camera by camera, and another camera's points belong to its own frames."""
    from gcl.perception.settings import feature_pixels

    h, w = frames.shape[1:3]
    side = max(1, int(video_size[0] * _INSET_FRACTION))
    size = (side, max(1, round(side * w / h)))
    encoder = vision.encoder
    numbers = np.flatnonzero(encoder.kept[: encoder.settings.points])  # the first camera's kept points
    first = len(numbers)
    pixels = feature_pixels(np.asarray(points)[:, : 2 * first].reshape(len(frames), first, 2), vision.image_size, size)
    # coloured by point number, as in the features stage's overlay.mp4
    return draw_pixels(resize_nearest(frames, size), pixels, radius=max(2, side // 40), colours=numbers,
                       outline=_POINT_OUTLINE)


_METRIC_LABELS = {"success_rate": "success rate", "true_cost": "true cost", "final_distance": "final distance",
                  "reward": "env reward"}


def global_curve(points: list[dict[str, Any]], metric: str) -> list[tuple[float, float]]:
    """(samples, metric) of π_θ's mean on the training conditions after each iteration, from the run's
    logs (``train/global_<metric>``; an env reward is −true cost); empty where they have none."""
    key = "true_cost" if metric == "reward" else metric
    sign = -1.0 if metric == "reward" else 1.0
    return [(float(p["scalars"]["train/samples"]), sign * float(p["scalars"][f"train/global_{key}"]))
            for p in points if f"train/global_{key}" in p["scalars"] and "train/samples" in p["scalars"]]


def _write_curves(run: TrainedRun, output: Path, initial: dict[str, float] | None) -> dict[str, str]:
    """curve_<metric>.png per metric of the training conditions: the controllers' samples (noisy:
    smoothed, with a band), the final controllers, π_θ where the logs have it, q_0's score."""
    label = f"{run.method} ({run.settings.init.source} init)"
    scored = initial or {}
    history = [h for h in run.history if h.get("controller") != "final"]
    final = [h for h in run.history if h.get("controller") == "final"]
    curves = {}
    for metric, ylabel in _METRIC_LABELS.items():
        if not run.history or not all(metric in h for h in run.history):
            continue
        if metric == "true_cost" and all("reward" in h for h in run.history):
            continue  # an env-scored task: its curve is the reward
        lines = {f"{label}: controllers' samples": learning_curves(history, metric),
                 f"{label}: final controllers": learning_curves(final, metric),
                 f"{label}: global policy (mean)": global_curve(run.log_points, metric)}
        path = output / f"curve_{metric}.png"
        plot_learning_curves(lines, path, ylabel, f"{run.task.name}: training conditions",
                             reference=scored.get(metric), reference_label="initial controller",
                             smooth=[f"{label}: controllers' samples"])
        curves[metric] = path.name
    return curves


def learning_curves(history: list[dict[str, Any]], metric: str) -> list[tuple[float, float]]:
    """(samples, metric) per scored controller of a run's history (one line of paper Fig. 2): each
    iteration's record is its controller before the update, plotted at the samples that trained it,
    and the final record the controller the run returns."""
    return [(float(h.get("controller_samples", h["samples"])), float(h[metric])) for h in history]


def evaluate(settings: EvalSettings, run_dir: Path, output: Path, workers: int | None = None) -> dict:
    """Score the run's controllers on ``settings.conditions``; write report.json, PNG curves, videos.

    Conditions are scored in ``workers`` processes (None: one per core, at most one per condition).
    Every condition and variant has its own random stream, so the report does not depend on it.
    Torch runs on one thread inside, as in :func:`gcl.pipelines.trainer.train`."""
    from gcl.perception.training import single_thread

    with single_thread():
        return _evaluate(settings, run_dir, output, workers)


def _variants(settings: EvalSettings, run: TrainedRun) -> list[Variant]:
    if not run.settings.ioc.kind.learns_cost:
        return [VARIANTS["global"]]  # the cloned network is the run's one policy
    wanted = ["initial", "controller", *(["reopt"] if settings.reoptimize else []),
              *(["global"] if run.global_policy is not None else [])]
    return [VARIANTS[v] for v in wanted]


def _split_conditions(run: TrainedRun, settings: EvalSettings, split: Split) -> list[Condition]:
    """The conditions one split stands for: the trained ones, a fixed split, or random draws."""
    task = run.task
    if split == Split.TRAIN:
        return [task.condition(run.split, c) for c in run.trained]
    if split == Split.RANDOM:
        return task.random_conditions(settings.count, settings.seed)
    if split == Split.VAL:  # the first --count fixed val draws (tuning: docs/tuning.md)
        return task.conditions(Split.VAL, count=settings.count)
    return task.conditions(split)


def eval_conditions(run: TrainedRun, settings: EvalSettings) -> list[tuple[Split, Condition]]:
    """(split, condition) for every condition of every split ``settings.conditions`` names; a split
    with none is one line (a dataset task without test demos, say)."""
    out = []
    for split in settings.conditions:
        conditions = _split_conditions(run, settings, split)
        if not conditions:
            raise UserError(f"eval.conditions: {run.task.name} has no {split} conditions (run {run.path})")
        out += [(split, c) for c in conditions]
    return out


def _evaluate_condition(run: TrainedRun, settings: EvalSettings, position: int, source: int,
                        video_dir: str | None) -> tuple[dict[str, dict[str, Any]], str | None]:
    """Every variant's record on the ``position``-th condition of :func:`eval_conditions`, and its
    video's path (one rollout of the policy: the global one when the run has it)."""
    cond = eval_conditions(run, settings)[position][1]
    ioc_samples = int(run.meta.get("samples_used", 0))
    records = {}
    for vi, variant in enumerate(_variants(settings, run)):
        rng = np.random.default_rng([settings.seed, EVAL_STREAMS.index(cond.split), cond.index, vi])
        extra = int(run.meta.get("optimisation_samples", 0)) if variant.optimised else 0
        samples_seen = ioc_samples if variant.learned else 0
        if variant.global_policy:
            policy = RobotPolicy(run.global_policy, run.task, run.features)
            samples = sample_policy(run.task, cond, policy, settings.rollouts)
            records[variant.name] = {"condition": cond.index, "source_condition": None,
                                     **score(run.task, cond, samples), "samples": samples_seen,
                                     "optimisation_samples": extra, "rollouts": len(samples)}
            continue
        if variant.name == "initial":
            controller = _initial(run, cond, source)
        elif variant.name == "controller":
            controller = run.final[source]
        else:
            controller, extra = _reoptimize(run, cond, source, settings, rng)
        records[variant.name] = {"condition": cond.index, "source_condition": source,
                                 **_score_variant(run, cond, controller, settings.rollouts, rng),
                                 "samples": samples_seen, "optimisation_samples": extra,
                                 "rollouts": settings.rollouts}
    if cond.split == Split.RANDOM:
        records = {v: {**r, "params": cond.to_json()["params"]} for v, r in records.items()}
    video = None
    if video_dir is not None and (cond.split != Split.RANDOM or cond.index < RANDOM_VIDEOS):
        rng = np.random.default_rng([settings.seed, EVAL_STREAMS.index(cond.split), cond.index, 99])
        shown = (RobotPolicy(run.global_policy, run.task, run.features) if run.global_policy is not None
                 else run.final[source])
        path = _video(run, cond, shown, Path(video_dir), rng)
        video = None if path is None else str(path)
    return records, video


class RunSetup(Setup):
    """The scoring workers' context: the run, loaded once per worker (this process uses its own)."""

    def __init__(self, run_dir: Path, run: TrainedRun) -> None:
        super().__init__(run)
        self.run_dir = str(run_dir)

    def __getstate__(self) -> dict[str, Any]:
        return {"key": self.key, "run_dir": self.run_dir}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.key, self.run_dir, self.local = state["key"], state["run_dir"], None

    def build(self) -> TrainedRun:
        return load_run(Path(self.run_dir))


def _score_conditions(settings: EvalSettings, run: TrainedRun, jobs: list[tuple[int, int | None]],
                      video_dir: Path | None, workers: int, bar: tqdm) -> list[tuple[dict[str, dict], str | None]]:
    """:func:`_evaluate_condition` of every (position, source) job, in job order, on the
    executor of ``settings.workers`` (else ``workers``) and ``settings.ray_address``: this process
    for one worker, else spawned processes or Ray actors (a worker costs a few seconds to start)."""
    args = [(settings, position, source, None if video_dir is None else str(video_dir)) for position, source in jobs]
    n = len(_variants(settings, run))
    if settings.ray_address:
        count = settings.workers  # None: the cluster's CPUs, at most one per condition
    else:
        count = min(settings.workers if settings.workers is not None else workers, len(jobs))
    with open_executor(count, settings.ray_address, len(jobs)) as executor:
        return executor.map(_evaluate_condition, args, setup=RunSetup(run.path, run),
                            on_result=lambda i, result: bar.update(n))


def _evaluate(settings: EvalSettings, run_dir: Path, output: Path, workers: int | None) -> dict:
    run = load_run(run_dir)
    task = run.task
    if settings.video and not task.cameras:
        raise UserError(f"{run_dir}: eval.video: task {task.name} has no cameras to render videos from "
                        "(leave out --video)")
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    trained = [task.condition(run.split, c) for c in sorted(run.final)]
    named = eval_conditions(run, settings)
    conds = [c for _, c in named]
    splits = list(settings.conditions)
    starts = {c.index: initial_state(task, c, run.features) for c in trained}  # none for a BC run
    variants = [v.name for v in _variants(settings, run)]
    ioc_samples = int(run.meta.get("samples_used", 0))
    video_dir = output / "videos" if settings.video else None
    if video_dir is not None:
        video_dir.mkdir(exist_ok=True)
    jobs = [(k, _nearest_trained(run, c, starts)) for k, c in enumerate(conds)]
    workers = min(os.cpu_count() or 1, len(conds)) if workers is None else int(workers)
    bar = tqdm(total=len(conds) * len(variants), desc=f"eval {task.name}", file=sys.stderr, unit="ctrl",
               disable=None)
    try:
        results = _score_conditions(settings, run, jobs, video_dir, workers, bar)
    finally:
        bar.close()
    per: dict[tuple[str, str], list[dict]] = {(split, v): [] for split in splits for v in variants}
    for (split, _), (records, _) in zip(named, results, strict=True):
        for v in variants:
            per[split, v].append(records[v])
    videos = {cond.name: str(Path(video).relative_to(output))
              for cond, (_, video) in zip(conds, results, strict=True) if video is not None}
    records = [{"task": task.name, "method": run.method, "cost": run.settings.cost,
                "init": run.settings.init.source, "variant": v, "split": split,
                **mean_scores(per[split, v]), "samples": ioc_samples if VARIANTS[v].learned else 0,
                "optimisation_samples": int(max((r["optimisation_samples"] for r in per[split, v]), default=0)),
                "action": "mean of π_θ, one rollout per condition" if VARIANTS[v].global_policy else
                f"sampled from the controller, {settings.rollouts} rollouts per condition",
                "rollouts": len(per[split, v]) * (1 if VARIANTS[v].global_policy else settings.rollouts),
                "per_condition": per[split, v]} for split in splits for v in variants]
    # the curves are of the training conditions: q_0's line is drawn when they are scored
    initial = mean_scores(per.get((Split.TRAIN if Split.TRAIN in splits else splits[0], "initial"), []))
    curves = _write_curves(run, output, initial if Split.TRAIN in splits else None)
    report = {"task": task.name, "run": str(Path(run_dir)), "split": ",".join(settings.conditions),
              **horizon_report(task, run.meta.get("num_demos")),  # T, and the training demos succeeding within it
              "settings": config.to_dict(settings),
              "records": records, "curves": curves, "videos": videos}
    files.write_json(output / REPORT, report)
    lines = [f"{task.name} {r['method']} {r['variant']:10s} ({r['split']}): success {100 * r['success_rate']:.0f}%, "
             + (f"env reward {r['reward']:.4g}" if "reward" in r else
                f"true cost {r['true_cost']:.4g}, final distance {r['final_distance']:.3g}")
             + f", samples {r['samples']}" for r in records]
    # paths relative to ``output``: the stage cache renames the folder into place afterwards
    return {"report": REPORT, "lines": lines, "table": report_table(records), "videos": sorted(videos.values()),
            "success_rate": {_record_key(r, splits): r["success_rate"] for r in records},
            "true_cost": {_record_key(r, splits): r["true_cost"] for r in records}}


def report_table(records: list[dict[str, Any]]) -> list[str]:
    """report.json's records as a text table, one row per variant and split: success, the task's
    metric (env reward where the env scores itself, else true cost and final distance), rollouts."""
    env = any("reward" in r for r in records)
    head = ["variant", "split", "success", *(["env reward"] if env else ["true cost", "final dist"]), "rollouts"]
    rows = [[r["variant"], r["split"], f"{100 * r['success_rate']:.0f}%",
             *([f"{r['reward']:.4g}"] if env else [f"{r['true_cost']:.4g}", f"{r['final_distance']:.3g}"]),
             str(r.get("rollouts", ""))] for r in records]
    widths = [max(len(row[i]) for row in [head, *rows]) for i in range(len(head))]

    def line(row: list[str]) -> str:
        return "  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths))).rstrip()

    return [line(head), line(["-" * w for w in widths]), *(line(row) for row in rows)]


def _record_key(record: dict, splits: list[str]) -> str:
    """A summary's key: the variant, or ``split/variant`` when several splits are scored."""
    return record["variant"] if len(splits) == 1 else f"{record['split']}/{record['variant']}"
