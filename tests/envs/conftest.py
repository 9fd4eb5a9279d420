"""Shared by the dataset-task tests: a robomimic-format Lift file of scripted demos (made with robosuite
and h5py by scripts/make_robomimic_lift.py) laid out as ``train`` lays out a dataset task's folder."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import h5py

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _lift_demo_task(base: Path, demos: int, valid: int) -> tuple[Path, dict[str, Any], list[dict[str, Any]]]:
    """``base/lift.hdf5`` of ``demos`` scripted Lift demos and their model XMLs under ``base/models``: the
    file, its ``env_args`` and one condition per demo (its ``states[0]`` and model file)."""
    spec = importlib.util.spec_from_file_location("make_robomimic_lift", ROOT / "scripts" / "make_robomimic_lift.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    path = base / "lift.hdf5"
    script.make_lift_file(path, demos=demos, valid=valid, seed=0, images=False, max_steps=80)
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
