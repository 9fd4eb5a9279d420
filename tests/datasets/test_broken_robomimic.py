"""Broken robomimic files (copies of robomimic v0.3 / robosuite 1.4.1 files, corrupted with h5py)
are refused by ingest, the first stage that reads them: one line naming the file, the demo and the
field, exit status 1, nothing left on disk."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

LIFT = Path(__file__).parents[1] / "data" / "robomimic" / "lift" / "low_dim_v141.hdf5"


def _env_args(f: h5py.File, edit) -> None:
    args = json.loads(f["data"].attrs["env_args"])
    edit(args)
    f["data"].attrs["env_args"] = json.dumps(args)


def _bad_json(f: h5py.File) -> None:
    f["data"].attrs["env_args"] = f["data"].attrs["env_args"][:-7]  # cut short: not JSON


def _unknown_env(f: h5py.File) -> None:
    _env_args(f, lambda a: a.update(env_name="LiftTheMoon"))


def _unknown_controller(f: h5py.File) -> None:
    _env_args(f, lambda a: a["env_kwargs"]["controller_configs"].update(type="OSC_WOBBLE"))


def _truncated_model(f: h5py.File) -> None:
    xml = f["data/demo_2"].attrs["model_file"]
    f["data/demo_2"].attrs["model_file"] = xml[: len(xml) // 2]


def _short_actions(f: h5py.File) -> None:
    for name in f["data"]:
        actions = f[f"data/{name}/actions"][()]
        del f[f"data/{name}/actions"]
        f[f"data/{name}"].create_dataset("actions", data=actions[:, :-1])


def _nan_states(f: h5py.File) -> None:
    states = f["data/demo_3/states"][()]
    states[7, 4] = np.nan
    f["data/demo_3/states"][...] = states


BROKEN = {
    "bad_env_args": (_bad_json, r"data: env_args: not valid JSON"),
    "unknown_env": (_unknown_env, r"data: env_args: env_name: 'LiftTheMoon' is not a robosuite environment"),
    "unknown_controller": (_unknown_controller, r"data: env_args\.env_kwargs\.controller_configs\.type: 'OSC_WOBBLE': "
                                                r"not a robosuite 1\.4 part controller"),
    "truncated_model": (_truncated_model, r"episode demo_2: model_file: not MJCF: XML does not parse"),
    "short_actions": (_short_actions, r"episode demo_1: actions: 6 columns, but the Lift env built from env_args "
                                      r"takes 7 actions"),
    "nan_states": (_nan_states, r"episode demo_3: states: contains NaN \(first at step 7\)"),
}


@pytest.mark.parametrize("kind", sorted(BROKEN))
def test_broken_robomimic_file_is_refused_at_ingest(tmp_path: Path, kind: str) -> None:
    corrupt, expected = BROKEN[kind]
    src = tmp_path / "lift.hdf5"
    shutil.copyfile(LIFT, src)
    with h5py.File(src, "r+") as f:
        corrupt(f)
    out = tmp_path / "demos"
    run = subprocess.run([sys.executable, "-m", "gcl.cli.main", "ingest", str(src), "--output", str(out)],
                         capture_output=True, text=True, timeout=300)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 1, run.stderr
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    assert re.match(f"gcl-pipeline: error: {re.escape(str(src))}: {expected}", lines[0]), lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lift.hdf5"]  # no output, no staging, no lock


def test_intact_file_passes_the_checks() -> None:
    from gcl.datasets.sources.hdf5 import demo_names, json_attr
    from gcl.datasets.validation import check_robomimic_file

    with h5py.File(LIFT, "r") as f:
        check_robomimic_file(f, LIFT, demo_names(f, LIFT), json_attr(f["data"], "env_args", LIFT, "data"))


def _native_short_actions(f: h5py.File) -> None:
    _short_actions(f)


def _native_unknown_env(f: h5py.File) -> None:
    info = json.loads(f["data"].attrs["env_info"])
    info["env_name"] = "LiftTheMoon"
    f["data"].attrs["env_info"] = json.dumps(info)


def _native_truncated_model(f: h5py.File) -> None:
    name = sorted(f["data"])[0]
    xml = f[f"data/{name}"].attrs["model_file"]
    f[f"data/{name}"].attrs["model_file"] = xml[: len(xml) // 3]


@pytest.mark.parametrize(("corrupt", "expected"), [
    (_native_short_actions, r"episode demo_?\d+: actions: 6 columns, but the Lift env built from env_info takes 7 actions"),
    (_native_unknown_env, r"data: env_info: env_name: 'LiftTheMoon' is not a robosuite environment"),
    (_native_truncated_model, r"episode demo_?\d+: model_file: not MJCF: XML does not parse"),
])
def test_broken_robosuite_native_file_is_refused_before_rendering(tmp_path: Path, robosuite_demo, corrupt,
                                                                   expected) -> None:
    from gcl.datasets import IngestSettings, ingest
    from gcl.errors import UserError
    from gcl.files import staged_directory

    src = tmp_path / "native.hdf5"
    shutil.copyfile(robosuite_demo[0], src)
    with h5py.File(src, "r+") as f:
        corrupt(f)
    with pytest.raises(UserError) as err, staged_directory(tmp_path / "out") as target:
        ingest(src, target, IngestSettings(format="robosuite", workers=1))
    assert re.match(f"{re.escape(str(src))}: {expected}", str(err.value)), str(err.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["native.hdf5"]
