"""gcl-pipeline: Guided Cost Learning (Finn, Levine & Abbeel, ICML 2016) from demonstrations.

Importing :mod:`gcl` sets the process environment that rendering and offline
dataset access need, before mujoco, robosuite or lerobot are imported:
``MUJOCO_GL=osmesa`` and ``PYOPENGL_PLATFORM=osmesa`` (unless the user set them)
and ``HF_HUB_OFFLINE=1`` (unless the user set it; ``--online`` turns it off).
It also sets ``OPENBLAS_NUM_THREADS=1`` (unless set) for numpy, if numpy is not yet imported: our
matrices are small (d ≤ 50), and a multi-threaded OpenBLAS ran a weighted 1200×47 product 40x
slower on 2 busy cores (79 ms against 1.9 ms) and one policy update 3.6-3.9x slower
(``benchmarks/policy_speed.py``, dX 20-40); one thread also makes the numbers independent of the
machine's core count.
"""

from __future__ import annotations

import os

__version__ = "0.1.0"

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
