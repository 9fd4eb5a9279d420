"""Test-wide environment: offline hub, a private HF_HOME, OSMesa rendering, one torch thread."""

from __future__ import annotations

import os
import tempfile

_HF_HOME = tempfile.mkdtemp(prefix="gcl-test-hf-")
os.environ["HF_HOME"] = _HF_HOME
os.environ["HF_LEROBOT_HOME"] = os.path.join(_HF_HOME, "lerobot")
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import gcl  # noqa: E402,F401  (sets the remaining process defaults)

try:
    import torch  # noqa: E402

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover - torch is a hard dependency
    pass


# the dataset-task tests' Lift demos: a robomimic-format file of scripted demos (robosuite + h5py, by
# gcl.pipelines.lift_file) laid out as ``train`` lays out a dataset task's folder
import json  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import h5py  # noqa: E402
import pytest  # noqa: E402


def _lift_demo_task(base: Path, demos: int, valid: int) -> tuple[Path, dict[str, Any], list[dict[str, Any]]]:
    """``base/lift.hdf5`` of ``demos`` scripted Lift demos and their model XMLs under ``base/models``: the
    file, its ``env_args`` and one condition per demo (its ``states[0]`` and model file)."""
    from gcl.pipelines.lift_file import make_lift_file

    path = base / "lift.hdf5"
    make_lift_file(path, demos=demos, valid=valid, seed=0, images=False, max_steps=80)
    (base / "models").mkdir()
    conditions = []
    with h5py.File(path) as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        for name in (f"demo_{i}" for i in range(demos)):
            (base / "models" / f"{name}.xml").write_text(str(f["data"][name].attrs["model_file"]))
            conditions.append({"demo": name, "initial_state": [float(v) for v in f["data"][name]["states"][0]],
                               "model_file": f"models/{name}.xml"})
    return path, env_args, conditions


@pytest.fixture(scope="session")
def lift_demo_task() -> Any:
    """:func:`_lift_demo_task`, for module fixtures to call with their own folder and demo counts."""
    return _lift_demo_task
