"""Spawned worker pools for the work that parallelises over episodes or conditions (rendering,
evaluation). Spawned, not forked: MuJoCo's OSMesa context and torch's threads do not survive a fork."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor


def worker_init() -> None:
    """Process defaults of a worker: OSMesa rendering, ``import gcl`` (one BLAS thread), one torch thread."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    import gcl  # noqa: F401  (process defaults)

    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def spawn_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes, each started with :func:`worker_init`."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=worker_init)
