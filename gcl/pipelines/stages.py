"""The four stages and ``run``: each wraps a stage body in the on-disk cache (docs/design.md §1, §5).

This is the only module that wires stages together. Every stage function takes its settings
dataclass (built once, by the CLI, by :func:`run` or by a Python caller with
:func:`gcl.pipelines.config.stage_settings` / :func:`train_settings`) and its input paths, and
returns a :class:`gcl.pipelines.cache.StageResult`.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcl import config
from gcl.errors import UserError
from gcl.files import log, remove_path, staging_owner, sweep_orphans, target_lock, write_json
from gcl.pipelines.cache import ResumeCheck, StageResult, StageSpec, check_disjoint, run_stage
from gcl.algorithms.settings import TrainSettings
from gcl.datasets.options import IngestSettings
from gcl.perception.settings import FeatureSettings
from gcl.pipelines.config import EvalSettings, stage_settings

STAGES = ("ingest", "features", "train", "eval")


@dataclass(frozen=True)
class Plan:
    """A stage ready to run: what it is computed from and how to build it."""

    spec: StageSpec
    build: Callable[[Path], Mapping[str, Any] | None]
    resumable: bool = False
    resume_check: ResumeCheck | None = None  # may an earlier partial build be continued? (cache.run_stage)


def _key_settings(options: Any, exclude: tuple[str, ...]) -> dict[str, Any]:
    """The settings a stage key hashes: all but those that change how fast, not what is written."""
    return {k: v for k, v in config.to_dict(options).items() if k not in exclude}


def _existing(path: Any, what: str) -> Path:
    p = Path(path).expanduser()
    if not p.exists():
        raise UserError(f"{p}: {what} not found")
    return p.absolute()


def _ingest_input(value: Any) -> tuple[str | Path, Path]:
    """The input as ingest takes it, and the path whose content identifies it."""
    from gcl.datasets.sources.lerobot_source import hub_cache, is_repo_id, repo_id_error

    p = Path(str(value)).expanduser()
    if p.exists():
        return p.absolute(), p.absolute()
    if is_repo_id(str(value)):
        cached = hub_cache() / str(value)
        if cached.is_dir():
            return str(value), cached
        raise UserError(f"{value}: repo id not found in the local hub cache "
                        f"({os.environ.get('HF_LEROBOT_HOME', '$HF_HOME/lerobot')}); ingest works offline")
    raise UserError(repo_id_error(str(value)))


def plan_ingest(settings: IngestSettings, source: str | Path | None = None) -> Plan:
    """The ingest stage of ``source`` (a file, folder or hub repo id), or of ``settings.generate``."""
    if source is None and not settings.generate:
        raise UserError("ingest: give an INPUT file or folder, or --generate TASK")
    inputs: dict[str, Path] = {}
    given: str | Path | None = None
    if source is not None:
        given, identity = _ingest_input(source)
        inputs["input"] = identity
    # The worker count changes how fast, not what is written: keep it out of the key.
    spec = StageSpec("ingest", _key_settings(settings, exclude=("workers",)), inputs)

    def build(work: Path) -> dict[str, Any]:
        from gcl.datasets.ingestion import ingest

        if settings.generate:  # demos from gcl.envs, which gcl.datasets does not import
            from gcl.pipelines.generate import open_generate

            return ingest(open_generate(settings), work, settings)
        return ingest(given, work, settings)

    return Plan(spec, build)


def plan_features(settings: FeatureSettings, dataset: Path) -> Plan:
    """The features stage of ``dataset`` (a LeRobot dataset with camera frames)."""
    dataset = _existing(dataset, "dataset")
    inputs = {"dataset": dataset}
    if settings.encoder is not None:
        inputs["encoder"] = _existing(settings.encoder, "encoder folder")
    # --write-dataset is a copy made from the stage's output, not part of it.
    spec = StageSpec("features", _key_settings(settings, exclude=("encoder", "write_dataset")), inputs)

    def build(work: Path) -> dict[str, Any]:
        from gcl.pipelines.features import extract_features

        return extract_features(dataset, work, settings)

    return Plan(spec, build)


def train_settings(raw: Mapping[str, Any], demos: Path | str) -> TrainSettings:
    """``[train]`` settings over the learner defaults of the task the run learns on (``--task``, else
    the one the demos name: :func:`gcl.pipelines.dataset_task.choose_task`)."""
    from gcl.pipelines.dataset_task import choose_task

    stage_settings("train", raw)  # a bad value is one line naming the setting before the demos are read
    choice = choose_task(raw.get("task"), _existing(demos, "demos dataset"))
    return stage_settings("train", {**raw, "task": choice.task}, choice.defaults)


def plan_train(settings: TrainSettings, demos: Path, features: Path | None = None, resume: bool = False) -> Plan:
    """The train stage on ``demos`` (and the ``features`` stage's output for vision)."""
    from gcl.pipelines.dataset_task import choose_task
    from gcl.pipelines.trainer import resume_check, train

    demos = _existing(demos, "demos dataset")
    features = _existing(features, "features folder") if features is not None else None
    source = choose_task(settings.task, demos).source
    inputs = {"demos": demos} | ({"features": features} if features is not None else {})
    # the worker count and the Ray address change how fast, not what is written: out of the key
    spec = StageSpec("train", _key_settings(settings, exclude=("workers", "ray_address")), inputs)
    return Plan(spec, lambda work: train(settings, demos, features, work, source=source, resume=resume),
                resumable=True, resume_check=lambda partial: resume_check(partial, settings))


def plan_eval(settings: EvalSettings, run: Path) -> Plan:
    """The eval stage of a train stage's output ``run``."""
    from gcl.pipelines.evaluate import evaluate

    run = _existing(run, "run directory")
    spec = StageSpec("eval", _key_settings(settings, exclude=("workers", "ray_address")), {"run": run})
    return Plan(spec, lambda work: evaluate(settings, run, work))


def execute(plan: Plan, output: Path, *, force: bool = False, resume: bool = False,
            resume_siblings: bool = False) -> StageResult:
    """Run a planned stage into ``output`` through the cache."""
    return run_stage(plan.spec, Path(output), plan.build, force=force, resume=resume,
                     resumable=plan.resumable, resume_check=plan.resume_check, resume_siblings=resume_siblings,
                     log=log)


def ingest(settings: IngestSettings, output: Path, *, source: str | Path | None = None,
           force: bool = False) -> StageResult:
    """``gcl-pipeline ingest``: ``source`` (or ``settings.generate``) into a LeRobot v3.0 dataset."""
    return execute(plan_ingest(settings, source), output, force=force)


def features(settings: FeatureSettings, dataset: Path, output: Path, *, force: bool = False) -> StageResult:
    """``gcl-pipeline features``: the spatial autoencoder of ``dataset``'s frames and its feature points;
    with ``settings.write_dataset`` also a copy of the dataset with the points as a feature."""
    plan = plan_features(settings, dataset)
    target = settings.write_dataset
    if target is not None:
        from gcl.datasets.feature_dataset import check_target

        check_target(dataset, target, features=output)
    result = execute(plan, output, force=force)
    if target is not None:
        from gcl.pipelines.features import write_feature_dataset

        write_feature_dataset(dataset, result.path, target)
    return result


def train(settings: TrainSettings, demos: Path, output: Path, *, features: Path | None = None, force: bool = False,
          resume: bool = False) -> StageResult:
    """``gcl-pipeline train``: Algorithm 1 (or a baseline) on ``demos``; settings from :func:`train_settings`."""
    return execute(plan_train(settings, demos, features, resume=resume), output, force=force, resume=resume)


def evaluate(settings: EvalSettings, run: Path, output: Path, *, force: bool = False) -> StageResult:
    """``gcl-pipeline eval``: the run's variants scored on the conditions ``settings`` names."""
    return execute(plan_eval(settings, run), output, force=force)


def run(tables: Mapping[str, Any], output: Path, *, force: bool = False,
        resume: bool = False) -> dict[str, StageResult]:
    """ingest → features → train → eval from one config (tables ``[ingest]``, ``[features]``,
    ``[train]``, ``[eval]``; a top-level ``seed`` applies to every stage that does not set one).

    Each stage's settings are built once, here, from its table (train's after ingest, over the
    defaults of the task the dataset names). Artifacts are content-addressed under
    ``OUTPUT/cache/<stage>/<key16>``; ``OUTPUT/<stage>`` links
    to the current one and ``OUTPUT/run.json`` lists them (written under the lock of
    ``OUTPUT/run.json``, so two runs at once on one output both finish). A stage whose key did not
    change is taken from the cache, so a second run with nothing changed does no work.
    ``[features]`` is optional (no vision); ``enabled = false`` in it skips the stage too.
    ``resume`` continues the train stage an interrupted run left in ``OUTPUT/cache/train`` when its
    settings match (``iterations`` may grow). What dead runs left under ``OUTPUT/cache`` is swept,
    except train's resumable partial folders.
    """
    unknown = sorted(set(tables) - {*STAGES, "seed"})
    if unknown:
        raise UserError(f"run: unknown config table(s) {', '.join(unknown)}; known: seed, {', '.join(STAGES)}")
    for name in ("ingest", "train", "eval"):
        if name not in tables:
            raise UserError(f"run: the config needs an [{name}] table")
    root = Path(output).absolute()
    seed = tables.get("seed")

    def section(name: str) -> dict[str, Any]:
        table = dict(tables.get(name) or {})
        if seed is not None:
            table.setdefault("seed", seed)
        return table

    ingest_table = section("ingest")
    source = ingest_table.pop("input", None)
    eval_settings = stage_settings("eval", {k: v for k, v in section("eval").items() if k != "run"})
    _check_videos(eval_settings, (tables.get("train") or {}).get("task"))
    ingest_plan = plan_ingest(stage_settings("ingest", ingest_table), source)
    check_disjoint(ingest_plan.spec, root)  # the run root against the demos, before any work
    _check_run_root(root)
    _sweep_cache(root)
    results: dict[str, StageResult] = {}

    def go(name: str, plan: Plan, **kw: Any) -> StageResult:
        target = root / "cache" / name / plan.spec.key()[:16]
        results[name] = execute(plan, target, force=force, **kw)
        return results[name]

    dataset = go("ingest", ingest_plan).path
    feature_dir = None
    feat_table = section("features") if "features" in tables else {"enabled": False}
    enabled = feat_table.pop("enabled", True)
    if not isinstance(enabled, bool):
        raise UserError(f"features.enabled: expected a boolean (true or false), got {enabled!r}")
    if enabled:
        feat_table.pop("dataset", None)
        feature_dir = go("features", plan_features(stage_settings("features", feat_table), dataset)).path
    train_table = {k: v for k, v in section("train").items() if k not in ("demos", "features")}
    train_plan = plan_train(train_settings(train_table, dataset), dataset, feature_dir, resume=resume)
    run_dir = go("train", train_plan, resume=resume, resume_siblings=True).path
    go("eval", plan_eval(eval_settings, run_dir))
    _write_links(root, results)
    return results


def _check_videos(settings: EvalSettings, task: Any) -> None:
    """``[eval] video`` on a built-in task without cameras is refused before any stage runs (a task
    built from the demos is checked by the eval stage itself)."""
    if not settings.video or not isinstance(task, str):
        return
    from gcl.envs import TASKS, get_task

    if task in TASKS and not get_task(task).cameras:
        raise UserError(f"eval.video: task {task} has no cameras to render videos from (leave out video)")


def _sweep_cache(root: Path) -> None:
    """Remove what dead runs left under ``root/cache`` (targets no live run holds); train keeps its
    partial folders for ``--resume``."""
    for name in STAGES:
        folder = root / "cache" / name
        if not folder.is_dir():
            continue
        kinds = ("old",) if name == "train" else ("partial", "old")
        for target in sorted({folder / owner[0] for p in folder.iterdir() if (owner := staging_owner(p))}):
            sweep_orphans(target, kinds=kinds)


def _check_run_root(root: Path) -> None:
    """``root/<stage>`` may be replaced only where it is a link (of an earlier run) and ``run.json``
    only where it is a run record: anything else there is the user's, and is refused."""
    if root.exists() and not root.is_dir():
        raise UserError(f"{root}: run: the output is not a folder")
    for name in STAGES:
        path = root / name
        if path.exists() and not path.is_symlink():
            raise UserError(f"{path}: run: exists and is not a link of an earlier run; nothing was changed")
    record = root / "run.json"
    if record.exists():
        try:
            data = json.loads(record.read_text())
        except (OSError, ValueError):
            data = None
        if not isinstance(data, dict) or not set(data) <= set(STAGES):
            raise UserError(f"{record}: run: exists and is not the record of an earlier run; nothing was changed")


def _write_links(root: Path, results: Mapping[str, StageResult]) -> None:
    """``root/<stage>`` links and ``root/run.json``, under the lock of ``root/run.json``."""
    record = {name: {"path": str(r.path), "key": r.key, "cached": r.cached} for name, r in results.items()}
    with target_lock(root / "run.json"):
        _check_run_root(root)
        for stale in root.glob(".*.link-*"):  # a link a dead run did not rename
            remove_path(stale)
        for name, result in results.items():
            tmp = root / f".{name}.link-{os.getpid()}-{secrets.token_hex(4)}"
            os.symlink(os.path.relpath(result.path, root), tmp)
            try:
                os.replace(tmp, root / name)
            except BaseException:
                tmp.unlink(missing_ok=True)
                raise
        write_json(root / "run.json", record, sort_keys=False)
