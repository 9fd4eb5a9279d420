"""gcl.pipelines.robomimic_export against real robomimic files.

The reference files in tests/data/robomimic/ were recorded under robosuite 1.4.1 and converted with
robomimic 0.3's own convert_robosuite.py / split_train_val.py / dataset_states_to_obs.py
(scripts/make_robosuite14_fixtures.py; tests/data/robomimic/README.md). Checked here: the writer
reproduces a fixture exactly from its arrays; scripts/make_robomimic_lift.py --schema robomimic
(robosuite 1.5.1, through the writer) writes the fixture's structure; ``gcl-pipeline ingest`` reads both.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from gcl.pipelines.robomimic_export import Demo, robomimic_observation, robomimic_split, write_robomimic

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "data" / "robomimic"
LIFT = FIXTURES / "lift" / "low_dim_v141.hdf5"
LIFT_IMAGE = FIXTURES / "lift" / "image_v141.hdf5"
LOW_DIM = {"lift": 10, "can": 14, "square": 14, "door": 14}  # task -> width of obs/object
# what robosuite's observables changed between 1.4.1 (the fixtures) and 1.5.1 (this venv)
ONLY_141 = {"robot0_eef_vel_ang", "robot0_eef_vel_lin"}
ONLY_151 = {"robot0_eef_quat_site"}


def _text(v: Any) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def _structure(path: Path) -> dict[str, Any]:
    """Everything but the values: groups, attrs, dataset dtypes and trailing shapes, mask encoding."""
    with h5py.File(path, "r") as f:
        env_args = json.loads(_text(f["data"].attrs["env_args"]))
        demos = {}
        for name, g in f["data"].items():
            demos[name] = {
                "attrs": sorted(g.attrs), "keys": sorted(g.keys()),
                "arrays": {k: (g[k].dtype.str, g[k].ndim) for k in g if isinstance(g[k], h5py.Dataset)},
                **{grp: {k: (g[grp][k].dtype.str, g[grp][k].shape[1:]) for k in g[grp]}
                   for grp in ("obs", "next_obs") if grp in g},
            }
        return {
            "root": sorted(f.keys()), "data_attrs": sorted(f["data"].attrs),
            "env_args": sorted(env_args), "type": env_args["type"], "kwargs": sorted(env_args["env_kwargs"]),
            "masks": {k: (f["mask"][k].dtype.kind, f["mask"][k].ndim) for k in f["mask"]},
            "demo_names": sorted(f["data"].keys()), "demos": demos,
        }


def _read_demos(path: Path) -> tuple[dict[str, Demo], str, dict[str, list[str]]]:
    with h5py.File(path, "r") as f:
        demos = {}
        for name, g in f["data"].items():
            demos[name] = Demo(actions=g["actions"][()], states=g["states"][()], rewards=g["rewards"][()],
                               dones=g["dones"][()], model_file=_text(g.attrs["model_file"]),
                               obs={k: g["obs"][k][()] for k in g["obs"]},
                               next_obs={k: g["next_obs"][k][()] for k in g["next_obs"]})
        masks = {k: [_text(v) for v in f["mask"][k][()]] for k in f["mask"]}
        return demos, _text(f["data"].attrs["env_args"]), masks


def _assert_same_file(a: Path, b: Path) -> None:
    """Same groups, datasets (dtype, shape, values, compression) and attributes."""
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        items_a, items_b = [], []
        fa.visit(items_a.append)
        fb.visit(items_b.append)
        assert sorted(items_a) == sorted(items_b)
        for name in ["/"] + items_a:
            xa, xb = fa[name], fb[name]
            assert sorted(xa.attrs) == sorted(xb.attrs), name
            for k in xa.attrs:
                va, vb = xa.attrs[k], xb.attrs[k]
                assert type(va) is type(vb) and np.array_equal(va, vb), f"{name}.attrs[{k}]"
            if isinstance(xa, h5py.Dataset):
                assert (xa.dtype, xa.shape, xa.compression) == (xb.dtype, xb.shape, xb.compression), name
                assert np.array_equal(xa[()], xb[()]), name


@pytest.mark.parametrize("task", sorted(LOW_DIM))
def test_fixtures_are_robomimic_v141_files(task: str) -> None:
    path = FIXTURES / task / "low_dim_v141.hdf5"
    with h5py.File(path, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        assert env_args["env_version"] == "1.4.1" and env_args["type"] == 1
        ctrl = env_args["env_kwargs"]["controller_configs"]
        assert ctrl["type"] == "OSC_POSE" and "damping" in ctrl and "body_parts" not in ctrl
        total = 0
        for name, g in f["data"].items():
            steps = g.attrs["num_samples"]
            total += steps
            assert g["obs/object"].shape == (steps, LOW_DIM[task]) and g["actions"].shape == (steps, 7)
            assert g["dones"].dtype == np.int64 and g["dones"][-1] == 1
            # robomimic's obs at t + 1 is a copy of next_obs at t
            for k in g["obs"]:
                assert np.array_equal(g["obs"][k][1:], g["next_obs"][k][:-1]), k
        assert f["data"].attrs["total"] == total
        members = sorted(_text(v) for k in f["mask"] for v in f["mask"][k][()])
        assert members == sorted(f["data"].keys())


@pytest.mark.parametrize("fixture", [LIFT, LIFT_IMAGE], ids=["low_dim", "image"])
def test_writer_reproduces_a_fixture(tmp_path: Path, fixture: Path) -> None:
    demos, env_args, masks = _read_demos(fixture)
    with h5py.File(fixture, "r") as f:
        compress = f["data/demo_1/obs/object"].compression == "gzip"
    out = write_robomimic(tmp_path / "copy.hdf5", demos, env_args, masks=masks, compress=compress)
    _assert_same_file(fixture, out)
    # obs given as T + 1 rows (the observation after the last action last) make the same file
    joined = {name: Demo(actions=d.actions, states=d.states, rewards=d.rewards, dones=d.dones,
                         model_file=d.model_file,
                         obs={k: np.concatenate([d.obs[k], d.next_obs[k][-1:]]) for k in d.obs})
              for name, d in demos.items()}
    _assert_same_file(fixture, write_robomimic(tmp_path / "joined.hdf5", joined, env_args, masks=masks,
                                               compress=compress))


def test_writer_defaults_and_errors(tmp_path: Path) -> None:
    demos, env_args, _ = _read_demos(LIFT)
    path = write_robomimic(tmp_path / "d.hdf5", list(demos.values()), json.loads(env_args))
    with h5py.File(path, "r") as f:
        assert sorted(f["data"].keys()) == ["demo_0", "demo_1", "demo_2"]
        assert f["data"].attrs["env_args"] == env_args  # dumped with indent 4, as robomimic does
        # robomimic's 90/10 split of three demos: no validation demo, an empty bytes array
        assert f["mask/valid"].shape == (0,) and f["mask/valid"].dtype.kind == "S"
        assert [_text(v) for v in f["mask/train"][()]] == ["demo_0", "demo_1", "demo_2"]
    names = [f"demo_{i}" for i in range(20)]
    split = robomimic_split(names)
    assert len(split["valid"]) == 2 and sorted(split["train"] + split["valid"]) == sorted(names)
    bad = Demo(actions=np.zeros((3, 7)), obs={"object": np.zeros((5, 10))})
    with pytest.raises(ValueError, match="rows per key"):
        write_robomimic(tmp_path / "bad.hdf5", [bad], env_args)
    assert not (tmp_path / "bad.hdf5").exists() and not list(tmp_path.glob(".*.tmp"))
    with pytest.raises(ValueError, match="not a demo"):
        write_robomimic(tmp_path / "bad.hdf5", demos, env_args, masks={"valid": ["demo_9"]})


def test_robomimic_observation_is_the_wrappers_view() -> None:
    raw = {"robot0_eef_pos": np.ones(3), "robot0_proprio-state": np.ones(40), "cube_pos": np.zeros(3),
           "object-state": np.arange(10.0), "agentview_image": np.arange(12, dtype=np.uint8).reshape(2, 2, 3)}
    view = robomimic_observation(raw)
    assert sorted(view) == ["agentview_image", "object", "robot0_eef_pos"]
    assert np.array_equal(view["object"], np.arange(10.0))
    assert np.array_equal(robomimic_observation(raw, flip_images=True)["agentview_image"], raw["agentview_image"][::-1])


@pytest.fixture(scope="module")
def script_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("lift") / "lift_robomimic.hdf5"
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "make_robomimic_lift.py"), "--output", str(path),
                          "--demos", "2", "--valid", "1", "--seed", "0", "--image-size", "32", "--schema", "robomimic"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return path


@pytest.mark.slow
def test_script_writes_the_fixture_structure(script_file: Path) -> None:
    ref, ours = _structure(LIFT), _structure(script_file)
    ref_image = _structure(LIFT_IMAGE)
    for key in ("root", "data_attrs", "env_args", "type", "masks"):
        assert ours[key] == ref[key], key
    assert set(ref["kwargs"]) <= set(ours["kwargs"])  # the 1.4.1 file's keywords, plus camera ones here
    assert ours["demo_names"] == ["demo_0", "demo_1"]  # robosuite's gather numbers from demo_1
    r, o, ri = ref["demos"]["demo_1"], ours["demos"]["demo_0"], ref_image["demos"]["demo_1"]
    assert (o["attrs"], o["keys"], o["arrays"]) == (r["attrs"], r["keys"], r["arrays"])
    for grp in ("obs", "next_obs"):
        low = {k: v for k, v in o[grp].items() if not k.endswith("_image")}
        assert set(r[grp]) - set(low) == ONLY_141 and set(low) - set(r[grp]) == ONLY_151, grp
        for k in set(low) & set(r[grp]):
            assert low[k] == r[grp][k], (grp, k)
        assert o[grp]["agentview_image"][0] == ri[grp]["agentview_image"][0] == "|u1"
        assert o[grp]["agentview_image"][1] == (32, 32, 3) and ri[grp]["agentview_image"][1] == (84, 84, 3)
    with h5py.File(script_file, "r") as f, h5py.File(LIFT_IMAGE, "r") as ref_f:
        for name, g in f["data"].items():
            assert g.attrs["num_samples"] == len(g["actions"]) and g["dones"][-1] == 1
            for k in g["obs"]:
                assert np.array_equal(g["obs"][k][1:], g["next_obs"][k][:-1]), k
        assert f["data"].attrs["total"] == sum(len(g["actions"]) for g in f["data"].values())
        # both upright: the white table fills the bottom of agentview, the robot the top
        for frames in (f["data/demo_0/obs/agentview_image"][0], ref_f["data/demo_1/obs/agentview_image"][0]):
            h = len(frames) // 4
            assert frames[-h:].mean() > frames[:h].mean() + 40


def _ingest(path: Path, out: Path) -> dict[str, Any]:
    run = subprocess.run([sys.executable, "-m", "gcl.cli.main", "ingest", str(path), "--output", str(out)],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads((out / "meta" / "info.json").read_text())


@pytest.mark.slow
def test_ingest_reads_the_fixture_and_the_script_file(tmp_path: Path, script_file: Path) -> None:
    ref = _ingest(LIFT, tmp_path / "ref")
    ours = _ingest(script_file, tmp_path / "ours")
    assert (ref["total_episodes"], ref["total_frames"]) == (3, 131)
    assert ours["total_episodes"] == 2
    for info in (ref, ours):
        assert "observation.state" in info["features"] and "action" in info["features"]
    assert "observation.images.agentview" in ours["features"]
