"""Demonstrations made in simulation by a task's expert (the demos of paper §6.1): the ``--generate``
source of the ingest stage. It lives here, not in gcl.datasets, because it runs gcl.envs."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from gcl.datasets.ingestion import ingest
from gcl.datasets.options import DEFAULT_IMAGE_SIZE, IngestSettings
from gcl.datasets.schema import Episode
from gcl.datasets.sources.base import SourceData
from gcl.envs import get_task, rollout
from gcl.errors import UserError
from gcl.files import staged_directory

DEFAULT_EPISODES = 8
ATTEMPTS_PER_EPISODE = 5


def open_generate(options: IngestSettings) -> SourceData:
    """Episode i follows train condition i mod C (C: ``conditions``, default the task's fixed training
    conditions), from the expert with rng seeded by (seed, i, try).

    Unless ``keep_failures``, a failed demo is retried (up to 5 tries) and never kept; the
    success rate over every try and each episode's condition index go to the provenance.
    """
    task = get_task(str(options.generate))
    conditions = task.conditions("train", count=options.conditions)
    camera = task.cameras[0] if task.cameras else None
    if options.cameras:
        wanted = [c for c in options.cameras if c not in task.cameras]
        if wanted:
            raise UserError(f"task {task.name}: camera: {wanted[0]!r} not among {task.cameras or '(no cameras)'}")
        camera = options.cameras[0]
    size = tuple(options.image_size or DEFAULT_IMAGE_SIZE)
    n = int(options.episodes or DEFAULT_EPISODES)
    meta: dict[str, Any] = {
        "format": "generate", "task": task.name, "episodes_requested": n, "seed": options.seed,
        "keep_failures": options.keep_failures, "conditions": [c.to_json() for c in conditions],
        "camera": camera, "image_size": list(size) if camera else None,
    }
    return SourceData(
        format="generate", fps=task.fps, state_names=list(task.state_names), action_names=list(task.action_names),
        cameras=[camera] if camera else [], task=options.task or f"{task.name}: expert demonstration",
        episodes=_episodes(task, conditions, camera, size, n, options, meta), meta=meta,
    )


def _episodes(task: Any, conditions: list, camera: str | None, size: tuple[int, int], n: int,
              options: IngestSettings, meta: dict[str, Any]) -> Iterator[Episode]:
    tries = successes = kept = 0
    for i in range(n):
        cond = conditions[i % len(conditions)]
        for attempt in range(ATTEMPTS_PER_EPISODE):
            rng = np.random.default_rng([options.seed, i, attempt])
            expert = task.expert(cond, rng)
            roll = rollout(task, cond, expert, camera=camera, image_size=size, rng=rng)
            ok = bool(task.success(roll.X[None], cond)[0])
            tries += 1
            successes += ok
            meta.update(attempts=tries, successes=successes, success_rate=successes / tries)
            if ok or options.keep_failures:
                break
        if not (ok or options.keep_failures):
            continue
        kept += 1
        meta["episodes_kept"] = kept
        images = {camera: roll.frames} if camera else {}
        yield Episode(
            roll.X, roll.U, images, "",
            {"episode": f"gen_{i}", "condition": cond.index, "condition_name": cond.name,
             "success": ok, "attempt": attempt, "source_file": f"generate:{task.name}"},
        )
    if kept == 0:
        raise UserError(f"generate:{task.name}: episodes: the expert succeeded in none of {tries} tries")


def generate_demos(task: str, episodes: int, output: Path | str, seed: int = 0, keep_failures: bool = False,
                   **options: Any) -> dict[str, Any]:
    """Write ``episodes`` expert demonstrations of ``task`` as a LeRobot dataset at ``output``, complete
    or not at all; ``options`` are further :class:`IngestSettings` fields. Returns the ingest summary."""
    opts = IngestSettings(generate=task, episodes=episodes, seed=seed, keep_failures=keep_failures, **options)
    with staged_directory(output) as target:
        return ingest(open_generate(opts), target, opts)
