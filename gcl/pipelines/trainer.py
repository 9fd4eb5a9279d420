"""The ``train`` stage body: runs :class:`GuidedCostLearning` into a run directory.

The algorithm object knows no files; this loop calls it, and after every iteration its callbacks
checkpoint the exact state (so ``--resume`` after a kill continues bit for bit), write the history
and advance the progress bar. The finished run is written by :mod:`gcl.pipelines.run_dir`.
"""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gcl import config
from gcl.envs import get_task
from gcl.errors import UserError
from gcl.files import jsonable
from gcl.pipelines import checkpoint as ckpt
from gcl.pipelines import run_dir
from gcl.pipelines.config import TrainSettings
from gcl.pipelines.dataset_task import (MODELS_DIR, build_dataset_task, dataset_demos, dataset_source,
                                        no_simulator_message)
from gcl.pipelines.demos import load_demos, load_live_features, parse_state_map
from gcl.pipelines.executor import open_executor, using
from gcl.pipelines.gcl_loop import GuidedCostLearning, guide_conditions, train_conditions
from gcl.pipelines.rollouts import warm_up

Callback = Callable[[GuidedCostLearning, dict[str, Any]], None]


# Settings that change how fast a run goes, not what it computes (docs/configuration.md).
SPEED_SETTINGS = ("workers", "ray_address")


def resume_key(settings: TrainSettings) -> dict[str, Any]:
    """The settings a checkpoint must match to be resumed (all but the iteration count and the
    speed settings), as JSON gives them back (tuples as lists), so a checkpoint's copy compares equal."""
    skip = ("iterations", *SPEED_SETTINGS)
    return json.loads(json.dumps(jsonable({k: v for k, v in config.to_dict(settings).items() if k not in skip})))


def _differing(saved: Any, now: Any, prefix: str = "") -> list[str]:
    """Dotted names of the settings whose values differ between two resume keys."""
    if isinstance(saved, dict) and isinstance(now, dict):
        out = []
        for k in sorted(set(saved) | set(now), key=str):
            out += _differing(saved.get(k), now.get(k), f"{prefix}{k}.")
        return out
    return [] if saved == now else [prefix.rstrip(".")]


def resume_check(work_dir: Path, settings: TrainSettings) -> bool | str:
    """Whether the newest checkpoint in ``work_dir`` can be continued with ``settings``: True, False
    (no checkpoint: nothing to resume) or one line saying which setting differs."""
    found = ckpt.load_latest_checkpoint(work_dir)
    if found is None:
        return False
    done, _, meta = found
    return _mismatch(done, meta, settings) or True


def _mismatch(done: int, meta: dict[str, Any], settings: TrainSettings) -> str | None:
    saved = meta.get("settings")
    if not isinstance(saved, dict):
        return "checkpoint: settings: missing"
    diff = _differing(saved, resume_key(settings))
    if diff:
        shown = ", ".join(f"train.{d}" for d in diff[:3]) + (f" and {len(diff) - 3} more" if len(diff) > 3 else "")
        return (f"checkpoint: settings: {shown} differ{'s' if len(diff) == 1 else ''} from the interrupted run's "
                "(only iterations may change on --resume)")
    if done > settings.iterations:
        return f"checkpoint: {done} iterations done already, more than iterations = {settings.iterations}"
    return None


def checkpointer(work_dir: Path) -> Callback:
    """A callback that saves the algorithm's exact state as the newest checkpoint in ``work_dir``."""

    def save(alg: GuidedCostLearning, record: dict[str, Any]) -> None:
        # the history first: a checkpoint on disk always has its iterations in history.json (a resume
        # recomputes an iteration the history is ahead by, bit for bit)
        run_dir.write_history(work_dir, alg.history)
        arrays, meta = alg.state()
        ckpt.save_checkpoint(work_dir, alg.iteration, arrays, meta | {"settings": resume_key(alg.settings)})

    return save


def _resumed(work_dir: Path, alg_args: tuple) -> GuidedCostLearning | None:
    found = ckpt.load_latest_checkpoint(work_dir)
    if found is None:
        return None
    done, arrays, meta = found
    task, settings, conditions, features, demos = alg_args
    why = _mismatch(done, meta, settings)
    if why is not None:
        raise UserError(f"{work_dir}: {why}; start a fresh run instead of resuming")
    return GuidedCostLearning.restore(task, settings, conditions, features, arrays, meta, demos=demos)


def train(settings: TrainSettings, demos: Path, features: Path | None, work_dir: Path, resume: bool = False,
          callbacks: Sequence[Callback] = ()) -> dict:
    """Run Algorithm 1 into ``work_dir`` (checkpoint per iteration; ``resume`` continues the last one).

    Torch runs on one thread inside (the caller's count is restored): the cost network and the
    feature tracker are small, so a second thread only adds contention, and the run does not
    depend on the core count. The rollouts of every iteration run on ``settings.workers`` processes
    (this one and ``workers − 1`` started once for the whole run) or Ray actors
    (``settings.ray_address``); each rollout has its own seed, so the run is the same whatever the
    worker count.
    """
    from gcl.perception.training import single_thread

    with single_thread():
        return _train(settings, demos, features, Path(work_dir), resume, callbacks)


def _setup(settings: TrainSettings, demos: Path, features: Path | None, work_dir: Path) -> tuple[Any, Any, Any]:
    """The task, the live feature tracker and D_demo of a run."""
    if settings.task is None:  # a task built from the demos' own simulator description
        source = dataset_source(demos)
        if source.kind != "robosuite":
            raise UserError(no_simulator_message(demos, source))
        dtask = build_dataset_task(demos, source, settings.state, settings.horizon,
                                   work_dir / run_dir.TASK_DIR / MODELS_DIR)
        task = dtask.task
        live = load_live_features(features, task) if features is not None else None
        return task, live, dataset_demos(demos, dtask, live, features)
    task = get_task(settings.task)
    live = load_live_features(features, task) if features is not None else None
    return task, live, load_demos(demos, task, live, features, state_map=parse_state_map(settings.state_map))


def _train(settings: TrainSettings, demos: Path, features: Path | None, work_dir: Path, resume: bool,
           callbacks: Sequence[Callback]) -> dict:
    demos, features = Path(demos), Path(features) if features is not None else None
    fresh = not work_dir.exists()
    work_dir.mkdir(parents=True, exist_ok=True)
    try:
        task, live, demo_set = _setup(settings, demos, features, work_dir)
        conds = train_conditions(task, settings, demo_set)
    except BaseException:
        if fresh:  # bad input before any work: nothing to resume, nothing left behind
            shutil.rmtree(work_dir, ignore_errors=True)
        raise
    if settings.ioc.method == "bc":  # behaviour cloning: no rollouts, so no workers
        from gcl.pipelines.behaviour_cloning import train_bc

        return train_bc(settings, work_dir, task, demo_set, features)
    # with local workers this process samples too: it holds a simulator (and the encoder) already
    workers = settings.workers
    if settings.task is None and workers is None and settings.ray_address is None:
        # a task built from robosuite demos carries gripper and controller state from one episode to
        # the next on its model, so by default its rollouts run in this process, in one fixed order
        workers = 1
    batches = sample_batches(settings, conds, len(guide_conditions(task, settings, demo_set)))
    with open_executor(workers, settings.ray_address, batches, share=True) as ex, using(ex):
        # the workers build their simulators and encoders while this process sets up the learner
        if conds:
            ex.prepare(ex.setup_for(task, live), warm=partial(warm_up, condition=conds[0]))
        return _iterate(settings, work_dir, resume, callbacks, task, live, demo_set, features, conds)


def sample_batches(settings: TrainSettings, conditions: Sequence[Any], guides: int = 0) -> int:
    """Sample batches of one iteration: one per condition, two for the baselines (q_k and the fixed
    q_0), and one per guide condition; by default there are no more workers than these."""
    return len(conditions) * (1 if settings.ioc.method == "gcl" else 2) + guides


def _iterate(settings: TrainSettings, work_dir: Path, resume: bool, callbacks: Sequence[Callback], task: Any,
             live: Any, demo_set: Any, features: Path | None, conds: list[Any]) -> dict:
    alg = _resumed(work_dir, (task, settings, conds, live, demo_set)) if resume else None
    if alg is None:
        ckpt.remove_checkpoints(work_dir)  # a fresh run never resumes someone else's checkpoint later
        alg = GuidedCostLearning.start(task, settings, demo_set, conds, live)
    bar = tqdm(total=settings.iterations, initial=alg.iteration, desc=f"train {task.name} {settings.ioc.method}",
               file=sys.stderr, unit="it", dynamic_ncols=True, disable=None)

    def progress(alg: GuidedCostLearning, record: dict[str, Any]) -> None:
        bar.update(1)
        bar.set_postfix(samples=record["samples"], ioc=f"{record['ioc_loss']:.3g}",
                        kl=f"{record['kl']:.3g}", success=f"{record['success_rate']:.0%}")

    steps = [checkpointer(work_dir), *callbacks, progress]
    try:
        while alg.iteration < settings.iterations:
            record = alg.iterate()
            for callback in steps:
                callback(alg, record)
    finally:
        bar.close()
    if not alg.history or alg.history[-1].get("controller") != "final":
        alg.score_final()  # the history ends with the controller the run returns
    summary = run_dir.write_run(work_dir, alg, demo_set, features)
    ckpt.remove_checkpoints(work_dir)
    return summary
