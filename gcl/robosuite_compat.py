"""Demo files of older robosuite releases on robosuite 1.5: their constructor arguments and the
observation names of robomimic's files. On the ground floor: ingest (gcl.datasets) replays native
files and the dataset task (gcl.envs) rebuilds their env, both through it.

robosuite ≤ 1.4 (robomimic's v0.1 files: 1.2.0; v0.3 files: 1.4.1) took one *part* controller config
per robot (``{"type": "OSC_POSE", "kp": 150, ...}``); robosuite 1.5 takes a *composite* one
(``{"type": "BASIC", "body_parts": {"right": {...}}}``) and refuses the old form.
:func:`convert_env_kwargs` turns the old form into the new with robosuite's own
``refactor_composite_controller_config``, keeping what the 1.4 controller read. The
constructor arguments of the 1.2-1.4 manipulation envs are all arguments of the 1.5 ones (1.5 adds
``lite_physics``, whose default steps the same states: MuJoCo's Euler step is ``step1`` + ``step2``).
A demo's 1.4 model XML names elements as 1.4 did: :func:`upgrade_model_xml` renames them.

robomimic's files hold its env wrapper's view of the observations, not robosuite's: ``object`` is
the recording robosuite's ``object-state``, whose order (and one sign) changed in 1.5, and the
hand velocities ``robot0_eef_vel_lin``/``_ang`` that robosuite 1.5 no longer has.
:func:`install_robomimic_view` gives a live 1.5 env those observations, laid out as the recording
release laid them out (:data:`OBJECT_LAYOUTS`), so a state map reads the same values from the
dataset and from the live env; :data:`OBS_NAMES` pairs robomimic's names with robosuite's.
"""

from __future__ import annotations

import copy
import inspect
import logging
import re
import warnings
from collections.abc import Mapping
from functools import lru_cache
from types import ModuleType
from typing import Any

import numpy as np

from gcl.errors import UserError

FIELD = "env_args.env_kwargs"


def _below_error(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.ERROR


@lru_cache(maxsize=1)
def import_robosuite() -> ModuleType:
    """``import robosuite`` with its console logging cut to errors, OpenCV image convention (row 0
    at the top) and robot-only models compiled when read (:func:`defer_robot_only_models`);
    robosuite's import is slow and logs warnings about optional extras."""
    logging.getLogger("robosuite_logs").addFilter(_below_error)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import robosuite
        import robosuite.macros as macros
    macros.IMAGE_CONVENTION = "opencv"
    logging.getLogger("robosuite_logs").setLevel(logging.ERROR)
    defer_robot_only_models()
    return robosuite


def defer_robot_only_models() -> None:
    """Compile robosuite's robot-only MjModels when first read, not at every env build.

    ``Robot.load_model`` ends with ``RobotModel.set_mujoco_model()``, which compiles the robot's own
    XML into an MjModel (more than half of building a Lift env) that only robosuite's whole-body IK
    reads; no controller this project builds does. The XML is serialised at that moment, as
    robosuite would compile it, and compiled on the first read of ``robot_model.mujoco_model``, so
    a reader gets the same model. (Such a late compile replaces MuJoCo's last-loaded XML, which
    ``MjSim.model.get_xml`` returns.)"""
    from xml.etree import ElementTree

    from robosuite.models.robots.robot_model import RobotModel

    if getattr(RobotModel, "_gcl_deferred", False):
        return

    def set_mujoco_model(self: Any, mujoco_model: Any = None) -> None:
        if mujoco_model is not None:
            self.mujoco_model = mujoco_model
        else:
            self.__dict__["_gcl_mujoco_model"] = None
            self.__dict__["_gcl_robot_xml"] = ElementTree.tostring(self.root, encoding="unicode")

    def get(self: Any) -> Any:
        xml = self.__dict__.pop("_gcl_robot_xml", None)
        if xml is not None:
            import mujoco

            self.__dict__["_gcl_mujoco_model"] = mujoco.MjModel.from_xml_string(xml)
        return self.__dict__.get("_gcl_mujoco_model")

    def put(self: Any, value: Any) -> None:
        self.__dict__.pop("_gcl_robot_xml", None)
        self.__dict__["_gcl_mujoco_model"] = value

    RobotModel._gcl_eager_set_mujoco_model = RobotModel.set_mujoco_model  # robosuite's own (benchmarks)
    RobotModel.set_mujoco_model = set_mujoco_model
    RobotModel.mujoco_model = property(get, put, doc="the robot-only MjModel, compiled when first read")
    RobotModel._gcl_deferred = True
NEW_LAYOUT, OLD_LAYOUT = "1.5", "1.4"  # robosuite ≥ 1.5 / robosuite 1.2–1.4 observation layouts
VIEW_MODALITY = "robomimic"  # the added observables' modality (their concatenation: robomimic-state)

# the keys each robosuite 1.2–1.4 part controller read; it ignored any other (its **kwargs)
_OSC_KEYS = ("input_max", "input_min", "output_max", "output_min", "kp", "damping_ratio", "impedance_mode",
             "kp_limits", "damping_ratio_limits", "position_limits", "orientation_limits", "uncouple_pos_ori",
             "control_delta", "interpolation", "ramp_ratio")
PART_KEYS_14: dict[str, tuple[str, ...]] = {
    "OSC_POSE": _OSC_KEYS,
    "OSC_POSITION": _OSC_KEYS,
    "JOINT_POSITION": ("input_max", "input_min", "output_max", "output_min", "kp", "damping_ratio",
                       "impedance_mode", "kp_limits", "damping_ratio_limits", "qpos_limits", "interpolation",
                       "ramp_ratio"),
    "JOINT_VELOCITY": ("input_max", "input_min", "output_max", "output_min", "kp", "velocity_limits",
                       "interpolation", "ramp_ratio"),
    "JOINT_TORQUE": ("input_max", "input_min", "output_max", "output_min", "torque_limits", "interpolation",
                     "ramp_ratio"),
}
# part controllers of robosuite ≤ 1.4 that robosuite 1.5 has no counterpart of
UNCONVERTIBLE = {"IK_POSE": "robosuite 1.4's IK_POSE solved IK with pybullet; 1.5's is another controller (MuJoCo "
                            "differential IK with its own gains), so the demos' actions would move the arm otherwise"}
# OSC settings robosuite 1.5 accepts but does not implement (it raises NotImplementedError when stepping)
_OSC_UNIMPLEMENTED = ("position_limits", "orientation_limits")

# (robomimic's name in a file, robosuite 1.5's live name, how the live env gives robomimic's)
OBS_NAMES: tuple[tuple[str, str, str], ...] = (
    ("object", "object-state", "robomimic copies object-state; laid out as the recording release did "
                               "(OBJECT_LAYOUTS), an added observable"),
    ("robot0_eef_vel_lin", "", "robosuite 1.2-1.4's inactive hand velocity (world frame), activated by robomimic; "
                               "robosuite 1.5 has none: an added observable"),
    ("robot0_eef_vel_ang", "", "as robot0_eef_vel_lin, angular"),
    ("", "robot0_proprio-state", "robomimic leaves the concatenation out"),
    ("<camera>_image", "<camera>_image", "the same name, rows flipped to upright; ingest names the video <camera>"),
)
ALIASES: dict[str, str] = {a: b for a, b, _ in OBS_NAMES if a and b and "<" not in a}
ALIASES.update({b: a for a, b in list(ALIASES.items())})

# robomimic's ``object``: the recording robosuite's object-state, part by part in its order: each a
# live robosuite 1.5 observable, its width and how it is read: "+" as it is, "-" negated (1.4's
# gripper_to_cube_pos was eef − cube, 1.5's is cube − eef), "fresh" an object-to-gripper pose
# recomputed from this sample's object pose (1.5 computes it before the object's pose, so its own
# lags one sample; 1.4 did not). From each release's ``_setup_observables``; 1.2.0 and 1.4.1 agree.
Part = tuple[str, int, str]


def _parts(*spec: str) -> tuple[Part, ...]:
    """``"name:width"``, ``"-name:width"`` (negated) or ``"~name:width"`` (fresh) → parts."""
    out = []
    for item in spec:
        how = {"-": "-", "~": "fresh"}.get(item[0], "+")
        name, width = item.lstrip("-~").split(":")
        out.append((name, int(width), how))
    return tuple(out)


_CAN = ("Can_pos:3", "Can_quat:4", "Can_to_robot0_eef_pos:3", "Can_to_robot0_eef_quat:4")
_NUT = ("SquareNut_pos:3", "SquareNut_quat:4", "SquareNut_to_robot0_eef_pos:3", "SquareNut_to_robot0_eef_quat:4")


def _fresh(names: tuple[str, ...]) -> tuple[str, ...]:
    """The object-to-gripper parts of ``names`` marked fresh."""
    return tuple(("~" if "_to_" in n else "") + n for n in names)


OBJECT_LAYOUTS: dict[str, dict[str, tuple[Part, ...]]] = {
    "Lift": {OLD_LAYOUT: _parts("cube_pos:3", "cube_quat:4", "-gripper_to_cube_pos:3"),
             NEW_LAYOUT: _parts("cube_pos:3", "cube_quat:4", "gripper_to_cube_pos:3")},
    "Stack": {OLD_LAYOUT: _parts("cubeA_pos:3", "cubeA_quat:4", "cubeB_pos:3", "cubeB_quat:4", "gripper_to_cubeA:3",
                                 "gripper_to_cubeB:3", "cubeA_to_cubeB:3"),
              NEW_LAYOUT: _parts("cubeA_pos:3", "cubeA_quat:4", "cubeB_pos:3", "cubeB_quat:4", "cubeA_to_cubeB:3",
                                 "gripper_to_cubeA:3", "gripper_to_cubeB:3")},
    "PickPlaceCan": {OLD_LAYOUT: _parts(*_fresh(_CAN)), NEW_LAYOUT: _parts(*_CAN[2:], *_CAN[:2])},
    "NutAssemblySquare": {OLD_LAYOUT: _parts(*_fresh(_NUT)), NEW_LAYOUT: _parts(*_NUT[2:], *_NUT[:2])},
    "Door": {OLD_LAYOUT: _parts("door_pos:3", "handle_pos:3", "door_to_eef_pos:3", "handle_to_eef_pos:3",
                                "hinge_qpos:1", "handle_qpos:1"),
             NEW_LAYOUT: _parts("door_pos:3", "handle_pos:3", "hinge_qpos:1", "door_to_eef_pos:3",
                                "handle_to_eef_pos:3", "handle_qpos:1")},
}
_OPTIONAL_PARTS = frozenset({"handle_qpos"})  # Door's latch angle, present only with use_latch


def parse_version(text: Any) -> tuple[int, ...] | None:
    """``"1.4.1"`` → (1, 4); None for no or an unreadable version."""
    m = re.match(r"^\s*(\d+)\.(\d+)", str(text)) if text is not None else None
    return (int(m[1]), int(m[2])) if m else None


def is_part_config(config: Any) -> bool:
    """A robosuite ≤ 1.4 controller config: one part, no ``body_parts``."""
    return isinstance(config, Mapping) and "type" in config and "body_parts" not in config


def recorded_layout(env_kwargs: Mapping[str, Any], env_version: Any = None) -> str:
    """The observation layout of the release that recorded the file: its ``env_version`` when known,
    else the form of its controller config (only robosuite ≤ 1.4 wrote the part form)."""
    version = parse_version(env_version)
    if version is not None:
        return OLD_LAYOUT if version < (1, 5) else NEW_LAYOUT
    configs = env_kwargs.get("controller_configs")
    configs = configs if isinstance(configs, list) else [configs]
    return OLD_LAYOUT if any(is_part_config(c) for c in configs) else NEW_LAYOUT


def convert_env_kwargs(env_name: str, env_kwargs: Mapping[str, Any],
                       env_version: Any = None) -> tuple[dict[str, Any], list[str]]:
    """robosuite ≤ 1.4 constructor arguments as robosuite 1.5 takes them, and one note per change.

    Arguments of robosuite ≥ 1.5 come back unchanged. What cannot be converted is a UserError naming
    the file field (``env_args.env_kwargs.controller_configs.type: ...``)."""
    version = parse_version(env_version)
    if version is not None and version[0] < 1:
        raise UserError(f"env_args.env_version: {env_version}: robosuite 0.x environments cannot be rebuilt on "
                        "robosuite 1.5 (other models, controllers and observation names)")
    kwargs, notes = copy.deepcopy(dict(env_kwargs)), []
    configs = kwargs.get("controller_configs")
    if isinstance(configs, list) or is_part_config(configs):
        kwargs["controller_configs"] = _convert_controllers(configs, robot_names(kwargs), notes)
    _check_arguments(env_name, kwargs)
    return kwargs, notes


def check_env_name(name: str, where: str) -> None:
    """A UserError unless robosuite has an environment called ``name``."""
    import_robosuite()
    from robosuite.environments.base import REGISTERED_ENVS

    if name not in REGISTERED_ENVS:
        known = ", ".join(sorted(n for n in REGISTERED_ENVS if not n.startswith("_")))
        raise UserError(f"{where}: env_name: {name!r} is not a robosuite environment (robosuite has: {known})")


def action_dimension(env_name: str, env_kwargs: Mapping[str, Any]) -> int:
    """How many actions the env that robosuite builds from ``env_kwargs`` (converted, as a task
    rebuilds it) takes; robosuite's own failure is a UserError naming ``env_args``."""
    import json

    kwargs, _ = convert_env_kwargs(env_name, env_kwargs)
    return _action_dimension(env_name, json.dumps(kwargs, sort_keys=True, default=str))


def describe_env(env_name: str, env_kwargs: Mapping[str, Any], env_version: Any, field: str) -> int:
    """Check a file's env description as robosuite sees it (a known env name, constructor arguments
    robosuite 1.5 takes or converts) and return the built env's action dimension; each failure is a
    UserError starting ``<field>: `` (e.g. ``demos.hdf5: data: env_args``). Ingest runs it in a worker
    process, so robosuite and the built model never weigh on the ingest's own memory."""
    check_env_name(env_name, field)
    head = field.rsplit(": ", 1)[0]
    try:
        convert_env_kwargs(env_name, env_kwargs, env_version)
        return action_dimension(env_name, env_kwargs)
    except UserError as exc:
        raise UserError(f"{head}: {exc}") from None


@lru_cache(maxsize=16)
def _action_dimension(env_name: str, kwargs_json: str) -> int:
    import json

    rs = import_robosuite()
    kwargs = json.loads(kwargs_json)
    kwargs.update(has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False, ignore_done=True)
    state = np.random.get_state()  # robosuite places objects from the global RNG; the caller's stays as it was
    try:
        env = rs.make(env_name, **kwargs)
    except Exception as exc:  # robosuite raises many kinds for a bad description
        text = str(exc).strip().splitlines()
        raise UserError(f"env_args: robosuite could not build {env_name!r}: {type(exc).__name__}"
                        f"{': ' + text[0] if text else ''}") from None
    finally:
        np.random.set_state(state)
    try:
        return len(env.action_spec[0])
    finally:
        env.close()


def robot_names(kwargs: Mapping[str, Any]) -> list[str]:
    """The ``robots`` argument as a list (robosuite takes one name or a list)."""
    robots = kwargs.get("robots", "Panda")
    return [str(r) for r in robots] if isinstance(robots, (list, tuple)) else [str(robots)]


def _convert_controllers(configs: Any, robots: list[str], notes: list[str]) -> Any:
    """One composite config per robot (a single one for a single robot), from part configs."""
    import_robosuite()
    from robosuite.controllers.composite.composite_controller_factory import refactor_composite_controller_config
    from robosuite.models.robots.robot_model import REGISTERED_ROBOTS

    per_robot = configs if isinstance(configs, list) else [configs] * len(robots)
    if len(per_robot) != len(robots):
        raise UserError(f"{FIELD}.controller_configs: {len(per_robot)} configs for {len(robots)} robots")
    out = []
    for i, (config, robot) in enumerate(zip(per_robot, robots, strict=True)):
        where = f"{FIELD}.controller_configs" + (f"[{i}]" if isinstance(configs, list) else "")
        if not is_part_config(config):
            out.append(config)
            continue
        if robot not in REGISTERED_ROBOTS:
            raise UserError(f"{FIELD}.robots: {robot!r} is not a robosuite 1.5 robot")
        part = convert_part_config(config, where, notes)
        out.append(refactor_composite_controller_config(part, robot, list(REGISTERED_ROBOTS[robot].arms)))
    return out if isinstance(configs, list) else out[0]


def convert_part_config(config: Mapping[str, Any], where: str, notes: list[str]) -> dict[str, Any]:
    """A robosuite 1.2–1.4 part controller config as the robosuite 1.5 part controller reads it: the
    keys 1.4 read, ``control_delta`` as ``input_type``, deltas in the world frame as 1.4 took them."""
    kind = config.get("type")
    if kind in UNCONVERTIBLE:
        raise UserError(f"{where}.type: {kind}: {UNCONVERTIBLE[kind]}")
    if kind not in PART_KEYS_14:
        raise UserError(f"{where}.type: {kind!r}: not a robosuite 1.4 part controller "
                        f"(convertible: {', '.join(PART_KEYS_14)})")
    read = PART_KEYS_14[kind]
    ignored = sorted(k for k in config if k != "type" and k not in read)
    if ignored:
        notes.append(f"{where}: {', '.join(ignored)} dropped (robosuite 1.4's {kind} ignored them)")
    part = {"type": kind, **{k: copy.deepcopy(v) for k, v in config.items() if k in read}}
    if kind.startswith("OSC"):
        for key in _OSC_UNIMPLEMENTED:
            if part.get(key) is not None:
                raise UserError(f"{where}.{key}: {part[key]}: robosuite 1.5's OSC does not implement limits "
                                "(it raises NotImplementedError on the first step)")
        part["input_type"] = "delta" if part.pop("control_delta", True) else "absolute"
        part["input_ref_frame"] = "world"
    notes.append(f"{where}: robosuite 1.4's {kind} → robosuite 1.5's composite config, the arm's part as 1.4 read it")
    return part


def _check_arguments(env_name: str, kwargs: Mapping[str, Any]) -> None:
    """One line for a constructor argument the robosuite 1.5 env does not take."""
    rs = import_robosuite()
    from robosuite.environments.base import REGISTERED_ENVS

    cls = REGISTERED_ENVS.get(env_name)
    if cls is None:
        return  # robosuite.make names the env itself
    params = inspect.signature(cls.__init__).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    for key in kwargs:
        if key not in params:
            raise UserError(f"{FIELD}.{key}: robosuite {rs.__version__}'s {env_name} takes no such argument")


# -- model XML -----------------------------------------------------------------------------------
# robosuite 1.5 renamed a ≤ 1.4 model's elements (a single-arm robot's gripper now belongs to its
# "right" arm) and one asset folder, and each robot gained a
# ``<arm>_center`` site its OSC reads; the rest of a 1.4 model is 1.5's (Door's hinge keeps its
# 1.4 damping and friction, as recorded)
_RENAMED_14 = ((re.compile(r"^gripper(\d+)_"), r"gripper\1_right_"),  # single-arm robots: their one arm is "right"
               (re.compile(r"^mount(\d+)_"), r"fixed_mount\1_"))
_ASSET_DIRS_14 = (("/models/assets/mounts/", "/models/assets/bases/"),)


def upgrade_model_xml(xml: str, robots: list[str]) -> str:
    """A demo's robosuite ≤ 1.4 model XML with robosuite 1.5's names (a 1.5 XML comes back as it is);
    then ``env.edit_model_xml`` points its assets at this machine's robosuite."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    if any(site.get("name", "").endswith("_right_center") for site in root.iter("site")):
        return xml
    for elem in root.iter():
        for key, value in elem.attrib.items():
            if key == "file":
                for old, new in _ASSET_DIRS_14:
                    value = value.replace(old, new)
            else:
                for pattern, new in _RENAMED_14:
                    value = pattern.sub(new, value)
            elem.set(key, value)
    for i, robot in enumerate(robots):
        _add_center_sites(root, f"robot{i}_", robot)
    return ET.tostring(root, encoding="unicode")


def accept_old_models(env: Any, robots: list[str]) -> None:
    """Have ``env.edit_model_xml`` (robosuite's hook for changing demo XMLs retroactively) upgrade a
    robosuite ≤ 1.4 model first, so restoring a demo's model works on robosuite 1.5."""
    edit = env.edit_model_xml
    env.edit_model_xml = lambda xml_str: edit(upgrade_model_xml(xml_str, robots))


def _add_center_sites(root: Any, prefix: str, robot: str) -> None:
    """robosuite 1.5's ``<arm>_center`` sites of ``robot``, in the body its own robot.xml puts them."""
    import xml.etree.ElementTree as ET
    from pathlib import Path

    rs = import_robosuite()
    path = Path(rs.__file__).parent / "models" / "assets" / "robots" / robot.lower() / "robot.xml"
    if not path.is_file():
        raise UserError(f"{FIELD}.robots: {robot!r}: no robosuite 1.5 model of this robot to upgrade its 1.4 model by")
    spec = ET.parse(path).getroot()
    bodies = {b.get("name"): b for b in root.iter("body")}
    for body in spec.iter("body"):
        for site in body.findall("site"):
            if site.get("name", "").endswith("_center") and site.get("name", "")[:-7] in ("right", "left"):
                target = bodies.get(prefix + body.get("name", ""))
                if target is not None:
                    ET.SubElement(target, "site", {**site.attrib, "name": prefix + site.get("name", "")})


# -- observations --------------------------------------------------------------------------------
def observation(obs: Mapping[str, Any], key: str) -> Any:
    """``obs[key]``, else the same observation under its other name (:data:`ALIASES`)."""
    if key in obs:
        return obs[key]
    other = ALIASES.get(key)
    if other is not None and other in obs:
        return obs[other]
    raise UserError(f"train.state: {key}: no such observation (has: {', '.join(sorted(obs))})")


def object_slice(env_name: str, name: str, layout: str = OLD_LAYOUT) -> str:
    """``object[a:b]``: where the observable ``name`` lies in robomimic's ``object`` of that layout."""
    start = 0
    for part, width, _ in OBJECT_LAYOUTS[env_name][layout]:
        if part == name:
            return f"object[{start}:{start + width}]"
        start += width
    raise KeyError(f"{env_name}: {name} is not part of robomimic's object")


def install_robomimic_view(env: Any, env_name: str, layout: str, needed: tuple[str, ...] = ()) -> list[str]:
    """Add robomimic's observations the live env lacks (``object`` in the recording release's layout,
    the hand velocities); the names added. Every key in ``needed`` must then be observable: else one
    line (``object`` of a robosuite ≤ 1.4 env that :data:`OBJECT_LAYOUTS` does not know, say)."""
    from robosuite.utils.observables import Observable

    obs = env._get_observations(force_update=True)
    added = []
    for name, fn in _view_sensors(env, env_name, layout, obs).items():
        if name not in env._observables:
            env.add_observable(Observable(name=name, sensor=fn, sampling_rate=env.control_freq))
            added.append(name)
    obs = env._get_observations(force_update=True)
    for key in needed:
        if key == "object" and "object" not in obs and layout == OLD_LAYOUT:
            raise UserError(f"train.state: object: the layout of robosuite ≤ 1.4's {env_name} object vector is not "
                            f"known here (known: {', '.join(OBJECT_LAYOUTS)}); name other observations")
        observation(obs, key)
    return added


def _view_sensors(env: Any, env_name: str, layout: str, obs: Mapping[str, Any]) -> dict[str, Any]:
    from robosuite.utils.observables import sensor

    sensors: dict[str, Any] = {}
    parts = _object_parts(env, env_name, layout, obs)
    if parts:
        width = sum(w for _, w, _ in parts)

        @sensor(modality=VIEW_MODALITY)
        def object(obs_cache):  # noqa: A001 - robomimic's name
            if not all(n in obs_cache for n, _, _ in parts):
                return np.zeros(width)
            return np.concatenate([_part_value(obs_cache, n, how) for n, _, how in parts])

        sensors["object"] = object
    for robot in env.robots:
        if len(robot.arms) == 1:
            sensors.update(_hand_velocity_sensors(env, robot, sensor))
    return sensors


def _part_value(obs_cache: Mapping[str, Any], name: str, how: str) -> np.ndarray:
    """One part of robomimic's ``object`` from this sample's observables."""
    if how == "fresh":  # "<obj>_to_<prefix>eef_pos|quat": the object's pose in the gripper frame
        import robosuite.utils.transform_utils as T

        obj, rest = name.split("_to_", 1)
        if all(k in obs_cache for k in (f"{obj}_pos", f"{obj}_quat", "world_pose_in_gripper")):
            pose = T.pose2mat((obs_cache[f"{obj}_pos"], obs_cache[f"{obj}_quat"]))
            pos, quat = T.mat2pose(T.pose_in_A_to_pose_in_B(pose, obs_cache["world_pose_in_gripper"]))
            return np.asarray(pos if rest.endswith("_pos") else quat, dtype=np.float64)
    value = np.asarray(obs_cache[name], dtype=np.float64).reshape(-1)
    return -value if how == "-" else value


def _object_parts(env: Any, env_name: str, layout: str, obs: Mapping[str, Any]) -> list[Part]:
    """The live observables behind robomimic's ``object`` (none where the layout is unknown)."""
    if env_name in OBJECT_LAYOUTS:
        parts = [p for p in OBJECT_LAYOUTS[env_name][layout] if p[0] in obs or p[0] not in _OPTIONAL_PARTS]
    elif layout == NEW_LAYOUT:  # the live object-state itself, observable by observable
        parts = [(n, int(np.asarray(obs[n]).size), "+") for n, o in env._observables.items()
                 if o.modality == "object" and n in obs]
    else:
        return []
    for name, width, _ in parts:
        if name not in obs or int(np.asarray(obs[name]).size) != width:
            return []
    return parts


def _hand_velocity_sensors(env: Any, robot: Any, sensor: Any) -> dict[str, Any]:
    """robosuite 1.2–1.4's ``eef_vel_lin``/``eef_vel_ang``: the hand body's world velocity."""
    body = robot.robot_model.eef_name[robot.arms[0]]
    pf = robot.robot_model.naming_prefix

    @sensor(modality=VIEW_MODALITY)
    def eef_vel_lin(obs_cache):
        return np.array(env.sim.data.get_body_xvelp(body))

    @sensor(modality=VIEW_MODALITY)
    def eef_vel_ang(obs_cache):
        return np.array(env.sim.data.get_body_xvelr(body))

    return {f"{pf}eef_vel_lin": eef_vel_lin, f"{pf}eef_vel_ang": eef_vel_ang}
