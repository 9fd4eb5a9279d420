"""robosuite native HDF5 (DataCollectionWrapper + gatherer): replayed states, OSMesa frames, pool rendering."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest
from conftest import assert_frames_match

from gcl.datasets import IngestSettings, detect_format, ingest, load_dataset
from gcl.errors import UserError


def test_robosuite_replay_in_pool(tmp_path, robosuite_demo):
    path, seen = robosuite_demo
    assert detect_format(path) == "robosuite"
    opts = IngestSettings(image_size=(32, 32), workers=2, fast_render=False, task="lift")
    summary = ingest(path, tmp_path / "out", opts)
    assert summary["episodes"] == 2 and summary["frames"] == 8 and summary["format"] == "robosuite"
    ds = load_dataset(tmp_path / "out")
    assert ds.fps == 20 and ds.cameras == ["agentview"] and len(ds.action_names) == 7
    with h5py.File(path) as f:
        actions = [f[f"data/demo_{i}/actions"][()] for i in (1, 2)]
    frames = ds.load_frames("agentview")
    for e, ep in enumerate(ds.episodes):
        np.testing.assert_array_equal(ep.actions, actions[e].astype(np.float32))
        assert ep.task == "lift"
        live = seen[e]
        for key in ("robot0_joint_pos", "robot0_gripper_qpos"):  # read straight from qpos: exact
            cols = [ds.state_names.index(f"{key}_{i}") for i in range(live[0][key].size)]
            np.testing.assert_allclose(ep.states[:, cols], np.stack([o[key] for o in live]), atol=1e-6)
        cols = [ds.state_names.index(f"cube_pos_{i}") for i in range(3)]
        # the live env's observation is taken after mj_step (kinematics one substep old); ours after forward()
        np.testing.assert_allclose(ep.states[:, cols], np.stack([o["cube_pos"] for o in live]), atol=5e-3)
        # a detailed 32x32 scene at crf 30 loses ~5 levels; 4 small random steps barely move the arm
        assert_frames_match(frames[e], np.stack([o["agentview_image"] for o in live]), tol=10.0, distinct=False)
    meta = json.loads((tmp_path / "out/meta/gcl_source.json").read_text())
    assert meta["env_info"]["env_name"] == "Lift" and [x["episode"] for x in meta["episodes"]] == ["demo_1", "demo_2"]


def test_robosuite_keeps_initial_state_model_and_sim_states(tmp_path, robosuite_demo):
    """What a simulator task restores a demo from: states[0], the model XML, every state."""
    path, _ = robosuite_demo
    ingest(path, tmp_path / "out", IngestSettings(image_size=(32, 32), workers=1))
    ds = load_dataset(tmp_path / "out")
    info = json.loads((tmp_path / "out/meta/info.json").read_text())
    assert info["features"]["observation.sim_state"]["dtype"] == "float64"
    assert "next.reward" not in info["features"] and info["splits"] == {"train": "0:2"}  # the file has neither
    with h5py.File(path) as f:
        for ep, name in zip(ds.episodes, ("demo_1", "demo_2"), strict=True):
            states, xml = f[f"data/{name}/states"][()], f[f"data/{name}"].attrs["model_file"]
            assert ep.meta["initial_sim_state"] == states[0].tolist()
            assert ep.meta["model_file"] == f"meta/gcl_models/{name}.xml"
            assert (tmp_path / "out" / ep.meta["model_file"]).read_text() == xml
            np.testing.assert_array_equal(ep.extras["observation.sim_state"], states)


def test_replayed_render_equals_live_render(robosuite_demo):
    """Before encoding, a replayed frame is the live env's frame up to its stale-by-one-substep kinematics."""
    from gcl.datasets.sources.robosuite_native import RenderJob, render_episode

    path, seen = robosuite_demo
    with h5py.File(path) as f:
        info = json.dumps(json.loads(f["data"].attrs["env_info"]), sort_keys=True)
    result = render_episode(RenderJob(str(path), "demo_2", info, ("agentview",), (32, 32), False))
    live = np.stack([o["agentview_image"] for o in seen[1]]).astype(int)
    err = np.abs(result["frames"]["agentview"].astype(int) - live).mean(axis=(1, 2, 3))
    assert err[0] < 0.05 and err.max() < 1.5, err
    fast = render_episode(RenderJob(str(path), "demo_2", info, ("agentview",), (32, 32), True))
    np.testing.assert_array_equal(fast["states"], result["states"])
    err_fast = np.abs(fast["frames"]["agentview"].astype(int) - live).mean(axis=(1, 2, 3))
    assert err_fast.max() < 8.0 and err_fast.min() > err.max(), err_fast  # no MSAA / shadows: close, not equal


def _broken_copy(src, dst, edit):
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


def _nan_state(f):
    states = f["data/demo_2/states"][()]
    states[3, 5] = np.inf
    del f["data/demo_2/states"]
    f["data/demo_2/states"] = states


def _short_actions(f):
    actions = f["data/demo_1/actions"][()]
    del f["data/demo_1/actions"]
    f["data/demo_1/actions"] = actions[:-1]


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (_nan_state, "episode demo_2: states: contains inf (first at step 3)"),
        (_short_actions, "episode demo_1: actions: length 3 differs from states length 4"),
    ],
)
def test_robosuite_bad_demo(tmp_path, robosuite_demo, edit, expected):
    bad = _broken_copy(robosuite_demo[0], tmp_path / "bad.hdf5", edit)
    with pytest.raises(UserError) as err:
        ingest(bad, tmp_path / "out", IngestSettings(image_size=(32, 32), workers=1))
    assert str(err.value) == f"{bad}: {expected}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.hdf5"]


def test_robosuite_unknown_camera(tmp_path, robosuite_demo):
    with pytest.raises(UserError, match=r"episode demo_1: camera nope: not in the model \(has: frontview"):
        ingest(robosuite_demo[0], tmp_path / "out", IngestSettings(cameras=["nope"], image_size=(32, 32), workers=1))
    assert not (tmp_path / "out").exists()
