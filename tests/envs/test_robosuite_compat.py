"""Demo files of robosuite <= 1.4 on robosuite 1.5 (gcl.robosuite_compat), on real robosuite envs:
the old controller config converts to one whose controller has the 1.4 parameters, what cannot be
converted is one line, robomimic's observation names resolve live, and every default state resolves
on a live env of its robosuite environment."""

from __future__ import annotations

import copy
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from gcl import robosuite_compat as compat
from gcl.envs.robosuite_common import import_robosuite
from gcl.envs.robosuite_dataset import (DEFAULT_STATES, DatasetTaskSpec, RobosuiteDatasetTask, StateMap, default_state,
                                        parse_entry)
from gcl.errors import UserError

FIXTURES = Path(__file__).resolve().parents[1] / "data" / "robomimic"
# controller_configs of robomimic's v0.1/v0.3 files (robosuite 1.2/1.4.1), "damping" spelling included
OLD_OSC_POSE = {"type": "OSC_POSE", "input_max": 1, "input_min": -1,
                "output_max": [0.05, 0.05, 0.05, 0.5, 0.5, 0.5], "output_min": [-0.05, -0.05, -0.05, -0.5, -0.5, -0.5],
                "kp": 150, "damping": 1, "impedance_mode": "fixed", "kp_limits": [0, 300], "damping_limits": [0, 10],
                "position_limits": None, "orientation_limits": None, "uncouple_pos_ori": True, "control_delta": True,
                "interpolation": None, "ramp_ratio": 0.2}
OLD_KWARGS = {"robots": ["Panda"], "controller_configs": OLD_OSC_POSE, "control_freq": 20, "has_renderer": False,
              "has_offscreen_renderer": False, "ignore_done": True, "use_object_obs": True, "use_camera_obs": False,
              "camera_depths": False, "camera_heights": 84, "camera_widths": 84, "reward_shaping": False}
BUILD = {"has_renderer": False, "has_offscreen_renderer": False, "use_camera_obs": False, "ignore_done": True,
         "hard_reset": False}


def _make(env_name: str, kwargs: dict) -> object:
    rs = import_robosuite()
    return rs.make(env_name, **{**kwargs, **BUILD})


@pytest.fixture(scope="module")
def envs():
    """One live robosuite 1.5 env per default-state environment, built from the converted 1.4 arguments."""
    built = {}
    for name in DEFAULT_STATES:
        kwargs, _ = compat.convert_env_kwargs(name, OLD_KWARGS, "1.4.1")
        built[name] = _make(name, kwargs)
    yield built
    for env in built.values():
        env.close()


def test_the_old_osc_pose_config_builds_a_controller_with_its_parameters(envs) -> None:
    kwargs, notes = compat.convert_env_kwargs("Lift", OLD_KWARGS, "1.4.1")
    assert OLD_KWARGS["controller_configs"] == OLD_OSC_POSE  # the file's own dict is left alone
    assert kwargs["controller_configs"]["type"] == "BASIC" and "lite_physics" not in kwargs
    assert any("damping, damping_limits dropped" in n for n in notes)
    env = envs["Lift"]
    arm = env.robots[0].part_controllers["right"]
    # robosuite 1.4's OSC read damping_ratio (default 1), never "damping": kd = 2 sqrt(kp) * 1
    np.testing.assert_array_equal(arm.kp, np.full(6, 150.0))
    np.testing.assert_allclose(arm.kd, np.full(6, 2 * np.sqrt(150.0)))
    np.testing.assert_array_equal(arm.output_max, OLD_OSC_POSE["output_max"])
    np.testing.assert_array_equal(arm.output_min, OLD_OSC_POSE["output_min"])
    np.testing.assert_array_equal(arm.input_max, np.ones(6))
    np.testing.assert_array_equal(arm.input_min, -np.ones(6))
    np.testing.assert_array_equal(arm.kp_min, np.zeros(6))
    np.testing.assert_array_equal(arm.kp_max, np.full(6, 300.0))
    assert (arm.input_type, arm.input_ref_frame) == ("delta", "world")
    assert (arm.impedance_mode, arm.uncoupling) == ("fixed", True)
    assert arm.interpolator_pos is None and arm.interpolator_ori is None  # "interpolation": null
    assert len(env.action_spec[0]) == 7


def test_interpolation_absolute_actions_and_new_configs_convert() -> None:
    linear = {**OLD_OSC_POSE, "interpolation": "linear", "ramp_ratio": 0.5, "control_delta": False}
    kwargs, _ = compat.convert_env_kwargs("Lift", {**OLD_KWARGS, "controller_configs": linear}, "1.4.1")
    part = kwargs["controller_configs"]["body_parts"]["right"]
    assert (part["interpolation"], part["ramp_ratio"], part["input_type"]) == ("linear", 0.5, "absolute")
    env = _make("Lift", kwargs)
    try:
        arm = env.robots[0].part_controllers["right"]
        assert arm.input_type == "absolute" and arm.interpolator_pos.total_steps == np.ceil(0.5 * 500 / 20)  # as 1.4
    finally:
        env.close()
    # a robosuite 1.5 file (composite config) comes back as it was; its layout is 1.5's
    composite, notes = compat.convert_env_kwargs("Lift", kwargs, "1.5.1")
    assert composite["controller_configs"] == kwargs["controller_configs"] and notes == []
    assert compat.recorded_layout(kwargs) == compat.NEW_LAYOUT
    assert compat.recorded_layout(OLD_KWARGS) == compat.OLD_LAYOUT  # no env_version: the config's form tells


@pytest.mark.parametrize(("change", "message"), [
    ({"type": "IK_POSE"}, r"^env_args\.env_kwargs\.controller_configs\.type: IK_POSE: robosuite 1\.4's IK_POSE"),
    ({"type": "OSC_SOMETHING"}, r"^env_args\.env_kwargs\.controller_configs\.type: 'OSC_SOMETHING': not a robosuite "
                                r"1\.4 part controller \(convertible: OSC_POSE, "),
    ({"position_limits": [[0, 0, 0], [1, 1, 1]]}, r"^env_args\.env_kwargs\.controller_configs\.position_limits: "),
])
def test_an_unconvertible_controller_is_one_line(change, message) -> None:
    config = {**OLD_OSC_POSE, **change}
    with pytest.raises(UserError, match=message) as err:
        compat.convert_env_kwargs("Lift", {**OLD_KWARGS, "controller_configs": config}, "1.4.1")
    assert "\n" not in str(err.value)


def test_other_unconvertible_arguments_are_one_line() -> None:
    cases = [
        ({**OLD_KWARGS, "gripper_visualization": False}, "1.4.1",
         r"^env_args\.env_kwargs\.gripper_visualization: robosuite 1\.5\.1's Lift takes no such argument$"),
        (OLD_KWARGS, "0.3.0", r"^env_args\.env_version: 0\.3\.0: robosuite 0\.x environments cannot be rebuilt"),
        ({**OLD_KWARGS, "robots": ["Panda", "Panda"], "controller_configs": [OLD_OSC_POSE]}, "1.4.1",
         r"^env_args\.env_kwargs\.controller_configs: 1 configs for 2 robots$"),
    ]
    for kwargs, version, message in cases:
        with pytest.raises(UserError, match=message) as err:
            compat.convert_env_kwargs("Lift", kwargs, version)
        assert "\n" not in str(err.value)


def test_the_task_converts_and_refuses_in_one_line(tmp_path) -> None:
    """RobosuiteDatasetTask.robosuite(): a 1.4 file's arguments build; an unconvertible one is one line
    naming the dataset and the field; robomimic's object[0:3] reads the live cube position."""
    state = StateMap(DEFAULT_STATES["Lift"][:3] + ("object[0:3]",), (3, 3, 2, 3), 0.05)
    spec = DatasetTaskSpec("Lift", copy.deepcopy(OLD_KWARGS), state, tuple(f"a{i}" for i in range(7)), 10, (),
                           {"train": []}, "demos/lift_v141")
    task = RobosuiteDatasetTask(spec, tmp_path)
    try:
        env = task.robosuite()
        assert any("OSC_POSE" in n for n in task.compat_notes)
        obs = env._get_observations(force_update=True)
        x = state.live()(obs, first=True)
        np.testing.assert_array_equal(x[-3:], obs["cube_pos"])
    finally:
        task.close()
    bad = {**OLD_KWARGS, "controller_configs": {**OLD_OSC_POSE, "type": "IK_POSE"}}
    task = RobosuiteDatasetTask(DatasetTaskSpec("Lift", bad, state, spec.action_names, 10, (), {"train": []},
                                                "demos/lift_v141"), tmp_path)
    with pytest.raises(UserError, match=r"^demos/lift_v141: env_args\.env_kwargs\.controller_configs\.type: IK_POSE"):
        task.robosuite()


def test_object_resolves_live_by_either_name(envs) -> None:
    """A plain robosuite env has object-state only: robomimic's "object" reads it (same layout in 1.5);
    a spec naming "object-state" reads robomimic's "object" of an offline episode."""
    rs = import_robosuite()
    env = rs.make("Lift", robots="Panda", **BUILD)
    try:
        obs = env._get_observations(force_update=True)
        assert "object" not in obs
        x = StateMap(("object[0:3]",), (3,), 0.05).live()(obs, first=True)
        np.testing.assert_array_equal(x, obs["cube_pos"])
    finally:
        env.close()
    episode = {"object": np.arange(20.0).reshape(2, 10)}
    x = StateMap(("object-state[7:10]",), (3,), 0.05).sequence(episode)
    np.testing.assert_array_equal(x, episode["object"][:, 7:10])
    with pytest.raises(UserError, match=r"^train\.state: door_pos: no such observation \(has: object\)$"):
        StateMap(("door_pos",), (3,), 0.05).sequence(episode)


def _view(env, name: str, layout: str) -> dict:
    """The live observations with robomimic's view in ``layout``; a view another test installed on
    this shared env is taken off first (one env records in one layout)."""
    for key in ("object",):
        env._observables.pop(key, None)
    compat.install_robomimic_view(env, name, layout)
    return env._get_observations(force_update=True)


@pytest.mark.parametrize("layout", [compat.OLD_LAYOUT, compat.NEW_LAYOUT])
@pytest.mark.parametrize("name", list(DEFAULT_STATES))
def test_each_default_state_resolves_live_by_both_names(envs, name, layout) -> None:
    """Each default entry "named|object[a:b]" of a file recorded in ``layout`` (robomimic's v0.1/v0.3
    files: robosuite <= 1.4's; its *_v15 files: 1.5's): the named observation and that layout's slice
    of the live "object" are the same values, of the width the entry implies; the 1.5 layout of the
    table is the live object-state itself."""
    env = envs[name]
    plain = env._get_observations(force_update=True)
    new = np.concatenate([compat._part_value(plain, n, how) for n, _, how in compat.OBJECT_LAYOUTS[name]["1.5"]
                          if n in plain])
    np.testing.assert_allclose(new, plain["object-state"], atol=1e-12)
    obs = _view(env, name, layout)
    assert {"object", "robot0_eef_vel_lin", "robot0_eef_vel_ang"} <= set(obs)
    assert obs["object"].size == plain["object-state"].size
    entries = default_state(name, layout)
    assert len(entries) == len(DEFAULT_STATES[name])
    if layout == compat.OLD_LAYOUT:
        assert entries == DEFAULT_STATES[name]
    for wanted in entries:
        alternatives = wanted.split("|")
        values = []
        for entry in alternatives:
            key, part, _ = parse_entry(entry)
            raw = np.asarray(compat.observation(obs, key), dtype=np.float64).reshape(-1)
            values.append(raw if part is None else raw[part])
        if len(alternatives) == 2:  # the object slice is where the layout puts the named observation
            assert alternatives[1] == compat.object_slice(name, alternatives[0], layout)
            np.testing.assert_allclose(values[1], values[0], atol=1e-12)
    x = StateMap(tuple(e.split("|")[-1] for e in entries),
                 tuple(int(np.asarray(compat.observation(obs, parse_entry(e.split("|")[0])[0])).size)
                       for e in entries), 0.05).live()(obs, first=True)
    dX = {"Lift": 11, "Stack": 14, "PickPlaceCan": 11, "NutAssemblySquare": 15, "Door": 13}[name]
    assert x.shape == (dX,) and np.all(np.isfinite(x))


def test_a_robosuite_14_model_xml_loads_on_robosuite_15(envs) -> None:
    """A 1.4 model (1.5's with the 1.4 names and no center site) upgrades to one the 1.5 env loads."""
    env = envs["Lift"]
    xml = env.sim.model.get_xml()
    old = (xml.replace("gripper0_right_", "gripper0_").replace('"fixed_mount0_', '"mount0_')
           .replace("/models/assets/bases/", "/models/assets/mounts/"))
    root = ET.fromstring(old)
    for body in root.iter("body"):
        for site in body.findall("site"):
            if site.get("name") == "robot0_right_center":
                body.remove(site)
    old = ET.tostring(root, encoding="unicode")
    assert "robot0_right_center" not in old and "gripper0_right_eef" not in old and "gripper0_eef" in old
    upgraded = compat.upgrade_model_xml(old, ["Panda"])
    assert compat.upgrade_model_xml(xml, ["Panda"]) == xml
    state = env.sim.get_state().flatten()
    env.reset_from_xml_string(env.edit_model_xml(upgraded))
    env.sim.set_state_from_flattened(state)
    env.sim.forward()
    assert env.sim.model.site_name2id("robot0_right_center") >= 0
    env.step(np.zeros(7))


FIXTURE_FILES = sorted([*FIXTURES.glob("*/low_dim_v141.hdf5"), *FIXTURES.glob("*/image_v141.hdf5")])


def test_the_robosuite_141_fixtures_are_there() -> None:
    assert {p.parent.name for p in FIXTURE_FILES} == {"lift", "can", "square", "door"}


@pytest.mark.parametrize("path", FIXTURE_FILES, ids=lambda p: p.parent.name + "/" + p.name)
def test_robomimic_v141_observations_are_the_live_view(path) -> None:
    """At a demo's recorded states, the live 1.5 env's robomimic view equals the file's low-dim obs."""
    import h5py

    with h5py.File(path, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        name = env_args["env_name"]
        kwargs, _ = compat.convert_env_kwargs(name, {k: v for k, v in env_args["env_kwargs"].items()
                                                     if k not in ("has_renderer", "has_offscreen_renderer",
                                                                  "use_camera_obs", "render_gpu_device_id")},
                                              env_args.get("env_version"))
        env = _make(name, kwargs)
        try:
            demo = f["data"][sorted(f["data"].keys())[0]]
            xml = compat.upgrade_model_xml(demo.attrs["model_file"], compat.robot_names(kwargs))
            env.reset_from_xml_string(env.edit_model_xml(xml))
            compat.install_robomimic_view(env, name, compat.OLD_LAYOUT)
            keys = [k for k in demo["obs"] if demo["obs"][k].dtype != np.uint8]
            for t in range(0, len(demo["states"]), max(1, len(demo["states"]) // 5)):
                env.sim.set_state_from_flattened(demo["states"][t])
                env.sim.forward()
                obs = env._get_observations(force_update=True)
                for key in keys:
                    np.testing.assert_allclose(np.asarray(obs[key], dtype=np.float64).reshape(-1),
                                               demo["obs"][key][t].reshape(-1), atol=1e-6, err_msg=f"{key} t={t}")
        finally:
            env.close()


LIFT_V141 = FIXTURES / "lift" / "low_dim_v141.hdf5"


def test_a_robomimic_v141_lift_demo_replays_and_succeeds(tmp_path) -> None:
    """The task of a robosuite-1.4.1 file: its demo's 1.4 model restores, x_0 is the file's, and the
    demo's actions, replayed on robosuite 1.5, stay within 3 mm of the recorded gripper and succeed."""
    import h5py

    with h5py.File(LIFT_V141, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        demo = f["data"]["demo_1"]
        (tmp_path / "demo_1.xml").write_text(demo.attrs["model_file"])
        states, actions = demo["states"][()], demo["actions"][()]
        obs = {k: demo["obs"][k][()] for k in ("robot0_eef_pos", "object")}
    state = StateMap(("robot0_eef_pos", "object[0:3]"), (3, 3), 0.05)
    condition = {"demo": "demo_1", "initial_state": states[0].tolist(), "model_file": "demo_1.xml"}
    spec = DatasetTaskSpec("Lift", env_args["env_kwargs"], state, tuple(f"a{i}" for i in range(7)), len(actions),
                           (), {"train": [condition]}, str(LIFT_V141))
    task = RobosuiteDatasetTask(spec, tmp_path)
    try:
        env = task.make_env(task.fixed_conditions("train")[0])
        np.testing.assert_allclose(env.reset(), np.concatenate([obs["robot0_eef_pos"][0], obs["object"][0, :3]]),
                                   atol=1e-9)
        xs = np.stack([env.step(u) for u in actions[:-1]])
        assert np.abs(xs[:, :3] - obs["robot0_eef_pos"][1:]).max() < 3e-3
        env.step(actions[-1])
        assert env.success()
    finally:
        task.close()


def test_a_robot_only_model_is_compiled_when_read_and_is_robosuites(envs) -> None:
    """robosuite compiles a robot-only MjModel at every env build; import_robosuite defers it to the
    first read, which gives the model robosuite's own compile of that moment's robot XML gives."""
    import mujoco

    robot_model = envs["Lift"].robots[0].robot_model
    assert "_gcl_robot_xml" in robot_model.__dict__  # not compiled by the build
    xml = robot_model.__dict__["_gcl_robot_xml"]
    model = robot_model.mujoco_model
    eager = mujoco.MjModel.from_xml_string(xml)
    assert isinstance(model, mujoco.MjModel) and robot_model.mujoco_model is model
    assert (model.nq, model.nbody, model.njnt, model.nu) == (eager.nq, eager.nbody, eager.njnt, eager.nu)
    assert [model.body(i).name for i in range(model.nbody)] == [eager.body(i).name for i in range(eager.nbody)]
    assert "robot0_link7" in [model.body(i).name for i in range(model.nbody)]
    # a model handed in is kept as it is
    robot_model.set_mujoco_model(eager)
    assert robot_model.mujoco_model is eager
