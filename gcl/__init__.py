"""gcl-pipeline: Guided Cost Learning (Finn, Levine & Abbeel, ICML 2016) from demonstrations.

Importing :mod:`gcl` sets the process environment that rendering and offline
dataset access need, before mujoco, robosuite or lerobot are imported:
``MUJOCO_GL=osmesa`` and ``PYOPENGL_PLATFORM=osmesa`` (unless the user set them)
and ``HF_HUB_OFFLINE=1`` (unless the user set it; ``--online`` turns it off).
``gcl.load_policy(run_dir)`` (loaded on first use) gives a trained run with lerobot's policy interface
(:mod:`gcl.pipelines.lerobot_policy`).

It also sets ``OPENBLAS_NUM_THREADS=1`` (unless set) for numpy, if numpy is not yet imported: our
matrices are small (d ≤ 50), so OpenBLAS's threads cost more in synchronisation than they save
(docs/tuning.md has the figures), and one thread makes the numbers independent of the core count.
"""

from __future__ import annotations

import os

__version__ = "0.1.0"

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from gcl.lazy import lazy_names  # noqa: E402  (after the environment: it imports nothing heavy)

_WHERE = {"load_policy": "gcl.pipelines.lerobot_policy"}
__all__ = ["__version__", *_WHERE]
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
