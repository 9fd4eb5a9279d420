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
from gcl.algorithms.behaviour_cloning import BehaviourCloning
from gcl.algorithms.executor import open_executor, using
from gcl.algorithms.gcl_loop import GuidedCostLearning, Problem, guide_conditions, train_conditions
from gcl.algorithms.records import FINAL, CloningRecord, IterationRecord
from gcl.algorithms.rollouts import warm_up
from gcl.algorithms.settings import TrainSettings
from gcl.envs import get_task
from gcl.errors import UserError
from gcl.files import jsonable
from gcl.pipelines import checkpoint as ckpt
from gcl.pipelines import run_dir
from gcl.pipelines.dataset_task import MODELS_DIR, DatasetSource, build_dataset_task, dataset_demos
from gcl.pipelines.demos import load_demos, load_live_features, parse_state_map
from gcl.pipelines.train_log import TrainLog

Callback = Callable[[Any, Any], None]  # (the algorithm, its iteration's record: gcl.algorithms.records)


# Settings that change how fast a run goes, not what it computes (docs/configuration.md).
SPEED_SETTINGS = ("workers", "ray_address")


def resume_key(settings: TrainSettings) -> dict[str, Any]:
    """The settings a checkpoint must match to be resumed (all but the iteration count, the speed
    settings and the logs', which change nothing learned), as JSON gives them back (tuples as lists),
    so a checkpoint's copy compares equal."""
    skip = ("iterations", *SPEED_SETTINGS, "log")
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

    def save(alg: GuidedCostLearning, record: IterationRecord) -> None:
        # the history first: a checkpoint on disk always has its iterations in history.json (a resume
        # recomputes an iteration the history is ahead by, bit for bit)
        run_dir.write_history(work_dir, [r.to_json() for r in alg.history])
        arrays, meta = alg.state()
        ckpt.save_checkpoint(work_dir, alg.iteration, arrays, meta | {"settings": resume_key(alg.settings)})

    return save


def _resumed(work_dir: Path, problem: Problem) -> GuidedCostLearning | None:
    found = ckpt.load_latest_checkpoint(work_dir)
    if found is None:
        return None
    done, arrays, meta = found
    why = _mismatch(done, meta, problem.settings)
    if why is not None:
        raise UserError(f"{work_dir}: {why}; start a fresh run instead of resuming")
    return GuidedCostLearning.restore(problem, arrays, meta)


def train(settings: TrainSettings, demos: Path, features: Path | None, work_dir: Path, *,
          source: DatasetSource | None = None, resume: bool = False, callbacks: Sequence[Callback] = ()) -> dict:
    """Run Algorithm 1 (or behaviour cloning) into ``work_dir`` (checkpoint per iteration; ``resume``
    continues the last one). ``source``: the demos' provenance when the task is built from them
    (``settings.task`` None; :func:`gcl.pipelines.dataset_task.choose_task` decides which).

    Torch runs on one thread inside (the caller's count is restored): the cost network and the
    feature tracker are small, so a second thread only adds contention, and the run does not
    depend on the core count. The rollouts of every iteration run on ``settings.workers`` processes
    (this one and ``workers − 1`` started once for the whole run) or Ray actors
    (``settings.ray_address``); each rollout has its own seed, so the run is the same whatever the
    worker count.
    """
    from gcl.perception.training import single_thread

    if settings.task is None and source is None:
        raise ValueError("train: settings.task is None and no dataset source given (choose_task decides the task)")
    with single_thread():
        return _train(settings, Path(demos), None if features is None else Path(features), Path(work_dir),
                      source, resume, callbacks)


def _problem(settings: TrainSettings, demos: Path, features: Path | None, work_dir: Path,
             source: DatasetSource | None) -> Problem:
    """The task, the live feature tracker, D_demo and the conditions of a run."""
    if settings.task is None:  # a task built from the demos' own simulator description
        dtask = build_dataset_task(demos, source, settings.state, settings.horizon,
                                   work_dir / run_dir.TASK_DIR / MODELS_DIR)
        task = dtask.task
        live = load_live_features(features, task) if features is not None else None
        demo_set = dataset_demos(demos, dtask, live, features, rendered=settings.demo_features == "rendered")
    else:
        task = get_task(settings.task)
        live = load_live_features(features, task) if features is not None else None
        demo_set = load_demos(demos, task, live, features, state_map=parse_state_map(settings.state_map))
    conditions = train_conditions(task, settings, demo_set)
    return Problem(task, settings, demo_set, conditions, live)


def _train(settings: TrainSettings, demos: Path, features: Path | None, work_dir: Path,
           source: DatasetSource | None, resume: bool, callbacks: Sequence[Callback]) -> dict:
    fresh = not work_dir.exists()
    work_dir.mkdir(parents=True, exist_ok=True)
    try:
        problem = _problem(settings, demos, features, work_dir, source)
    except BaseException:
        if fresh:  # bad input before any work: nothing to resume, nothing left behind
            shutil.rmtree(work_dir, ignore_errors=True)
        raise
    if not settings.ioc.kind.learns_cost:  # behaviour cloning: no rollouts, so no workers
        bc = BehaviourCloning(problem.task, settings, problem.demos)
        log = TrainLog(work_dir, settings, done=0, features=problem.features)
        try:
            _loop(bc, work_dir, callbacks, f"train {problem.task.name} bc", checkpoints=False, log=log)
        finally:
            log.close()
        return run_dir.write_bc_run(work_dir, bc, features)
    # with local workers this process samples too: it holds a simulator (and the encoder) already
    workers = settings.workers
    if settings.task is None and workers is None and settings.ray_address is None:
        # a task built from robosuite demos builds a robosuite env for each demo model it meets
        # (seconds each, once; robosuite_dataset.MODEL_ENVS at most); every worker would
        # build its own set again, so by default its rollouts run in this process (every episode
        # starts from a full reset, so the worker count does not change them)
        workers = 1
    guides = len(guide_conditions(problem.task, settings, problem.demos))
    batches = sample_batches(settings, problem.conditions, guides)
    with open_executor(workers, settings.ray_address, batches, share=True) as ex, using(ex):
        # the workers build their simulators and encoders while this process sets up the learner
        if problem.conditions:
            ex.prepare(ex.setup_for(problem.task, problem.features),
                       warm=partial(warm_up, condition=problem.conditions[0]))
        return _run_gcl(problem, features, work_dir, resume, callbacks)


def sample_batches(settings: TrainSettings, conditions: Sequence[Any], guides: int = 0) -> int:
    """Sample batches of one iteration: one per condition, two for the baselines (q_k and the fixed
    q_0), and one per guide condition; by default there are no more workers than these."""
    return len(conditions) * settings.ioc.kind.batches_per_condition + guides


def _progress(alg: Any, record: IterationRecord | CloningRecord, bar: tqdm) -> None:
    bar.update(1)
    if isinstance(record, CloningRecord):
        bar.set_postfix(loss=f"{record.bc_loss:.3g}")
    else:
        bar.set_postfix(samples=record.samples, ioc=f"{record.ioc_loss:.3g}",
                        kl=f"{record.means['kl']:.3g}", success=f"{record.means['success_rate']:.0%}")


def _loop(alg: Any, work_dir: Path, callbacks: Sequence[Callback], desc: str, checkpoints: bool = True,
          log: TrainLog | None = None) -> None:
    """Iterate ``alg`` to ``settings.iterations``, calling the logger, the checkpointer (GCL),
    ``callbacks`` and the progress bar after each iteration (the logger first: a checkpointed
    iteration always has its point in the logs)."""
    total = alg.settings.iterations
    bar = tqdm(total=total, initial=alg.iteration, desc=desc, file=sys.stderr, unit="it", dynamic_ncols=True,
               disable=None)
    steps = [*([log] if log is not None else []), *([checkpointer(work_dir)] if checkpoints else []), *callbacks,
             partial(_progress, bar=bar)]
    try:
        while alg.iteration < total:
            record = alg.iterate()
            for callback in steps:
                callback(alg, record)
    finally:
        bar.close()


def _run_gcl(problem: Problem, features: Path | None, work_dir: Path, resume: bool,
             callbacks: Sequence[Callback]) -> dict:
    alg = _resumed(work_dir, problem) if resume else None
    if alg is None:
        ckpt.remove_checkpoints(work_dir)  # a fresh run never resumes someone else's checkpoint later
        alg = GuidedCostLearning.start(problem)
    log = TrainLog(work_dir, problem.settings, done=alg.iteration, features=problem.features)
    try:
        _loop(alg, work_dir, callbacks, f"train {problem.task.name} {problem.settings.ioc.method}", log=log)
        if not alg.history or alg.history[-1].controller != FINAL:
            alg.score_final()  # the history ends with the controller the run returns
        log(alg, alg.history[-1])
    finally:
        log.close()
    summary = run_dir.write_run(work_dir, alg, problem.demos, features)
    ckpt.remove_checkpoints(work_dir)
    return summary
