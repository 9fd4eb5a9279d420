"""A control step of a robosuite env without robosuite's per-substep Python: the same operational-space
control and the same MuJoCo calls as robosuite 1.5's ``env.step``, in a tight loop.

robosuite's ``env.step`` runs, per physics substep (``control_timestep / model_timestep`` of them,
25 at 20 Hz): ``mj_step1`` (``mj_forward`` without ``lite_physics``), ``robot.control`` (the
composite controller's parts, each refreshing its robot state by name lookups, the OSC law of
``OperationalSpaceController.run_controller``, the gripper's joint-velocity command), ``mj_step2``
(``mj_step``) and an update of every observable. :class:`FastOSCStep` makes the same MuJoCo calls
and, in the first substep, lets robosuite's own objects set the goals (the arm's OSC goal, the
gripper's integrated command) and the gripper's command; the arm's torques of every substep (the OSC
law, Khatib 1987; but the first substep after a reset, where robosuite's ``run_controller`` uses the
robot state its new controller cached at the reset) come from one compiled kernel that reads the Jacobian, mass matrix and bias forces
by index and calls robosuite's own compiled ``opspace_matrices``, ``orientation_error`` and
``nullspace_torques`` on operands of the layouts robosuite gives them, so the states equal
robosuite's to the last bit. The later substeps run whole in compiled code: the kernel calls
MuJoCo's C functions (``mj_step1``/``mj_step2`` or ``mj_forward``/``mj_step``, ``mj_jacSite``,
``mj_fullM``) by their addresses in the MuJoCo library the bindings load, on the model's and data's
own structs, so a control step pays Python once, not once per substep. The gripper's command is
constant within a control step (no interpolator), so its actuators keep the first substep's value. Observables are not updated (the
tasks read MuJoCo's state, or force an update), nor are the robot's ``recent_*`` buffers (Wipe
alone reads them, and Wipe is not covered); the env's timestep, time and done flag advance as
robosuite's do; the reward is left to the caller (``env.reward``). The kernel compiles on first use
and numba keeps it in ``__pycache__`` (tens of seconds once per checkout, then a fraction of one).

Where an env or controller is not covered (not one fixed-base single-arm robot with the BASIC
composite controller, an arm controller other than OSC_POSE/OSC_POSITION, an interpolator, an env
that overrides ``step``/``_pre_action``/``_post_action``), :func:`fast_step_for` says why and the
caller keeps robosuite's ``env.step``. ``GCL_ROBOSUITE_STEP=robosuite`` forces robosuite's path.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
from typing import Any

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from gcl.robosuite_compat import import_robosuite

import_robosuite()  # robosuite's logging quiet before its modules load
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error  # noqa: E402

STEP_ENV_VAR = "GCL_ROBOSUITE_STEP"
STEP_PATHS = ("fast", "robosuite")
DEFAULT_STEP_PATH = "fast"

# MuJoCo's C functions the substep kernel calls (all void; pointers, and mj_jacSite's int site id)
_C_FUNCTIONS = ("mj_step1", "mj_step2", "mj_forward", "mj_step", "mj_jacSite", "mj_fullM")


@functools.cache
def mujoco_c_functions() -> dict[str, int] | None:
    """Addresses of :data:`_C_FUNCTIONS` in the MuJoCo library that ``mujoco``'s bindings load, or None
    where that library is not found next to them (the substeps then run one by one in Python)."""
    here = os.path.dirname(mujoco.__file__)
    names = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib"))
                   + glob.glob(os.path.join(here, "mujoco.dll")))
    if not names:
        return None
    try:
        lib = ctypes.CDLL(names[0])  # already loaded by the bindings: the same instance
        return {name: ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in _C_FUNCTIONS}
    except (OSError, AttributeError):
        return None


def _c_call(typingctx, fn, *args):
    """``void fn(...)`` at the integer address ``fn``: 64-bit integer arguments pass as pointers,
    32-bit ones as C ints."""
    def codegen(context, builder, signature, llargs):
        pointer = ir.IntType(8).as_pointer()
        operands, kinds = [], []
        for ty, value in zip(signature.args[1:], llargs[1:]):
            if ty.bitwidth == 64:
                operands.append(builder.inttoptr(value, pointer))
                kinds.append(pointer)
            else:
                operands.append(value)
                kinds.append(ir.IntType(ty.bitwidth))
        callee = builder.inttoptr(llargs[0], ir.FunctionType(ir.VoidType(), kinds).as_pointer())
        builder.call(callee, operands)
        return context.get_dummy_value()

    if not all(isinstance(a, types.Integer) for a in (fn, *args)):
        return None
    return types.void(fn, *args), codegen


@intrinsic
def _c_call2(typingctx, fn, a, b):
    return _c_call(typingctx, fn, a, b)


@intrinsic
def _c_call3(typingctx, fn, a, b, c):
    return _c_call(typingctx, fn, a, b, c)


@intrinsic
def _c_call5(typingctx, fn, a, b, c, d, e):
    return _c_call(typingctx, fn, a, b, c, d, e)


def step_path() -> str:
    """``fast`` or ``robosuite``, from :data:`STEP_ENV_VAR` (default ``fast``)."""
    from gcl.errors import UserError

    value = os.environ.get(STEP_ENV_VAR, DEFAULT_STEP_PATH).strip().lower() or DEFAULT_STEP_PATH
    if value not in STEP_PATHS:
        raise UserError(f"{STEP_ENV_VAR}: {value!r} is not one of {', '.join(STEP_PATHS)}")
    return value


def uncovered(env: Any) -> str | None:
    """Why :class:`FastOSCStep` cannot reproduce ``env.step`` for this env, or None when it can."""
    from robosuite.controllers.composite.composite_controller import CompositeController
    from robosuite.controllers.parts.arm.osc import OperationalSpaceController
    from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
    from robosuite.environments.base import MujocoEnv
    from robosuite.environments.robot_env import RobotEnv
    from robosuite.robots.fixed_base_robot import FixedBaseRobot

    if not hasattr(opspace_matrices, "py_func"):
        return "robosuite's control helpers without numba (macros.ENABLE_NUMBA off)"
    cls = type(env)
    for name, base in (("step", MujocoEnv), ("_pre_action", RobotEnv), ("_post_action", MujocoEnv)):
        if getattr(cls, name) is not getattr(base, name):
            return f"{cls.__name__} overrides {name}"
    if getattr(env, "viewer", None) is not None or getattr(env, "has_renderer", False):
        return "an on-screen viewer"
    if len(env.robots) != 1 or type(env.robots[0]) is not FixedBaseRobot:
        return "not one fixed-base robot"
    robot = env.robots[0]
    composite = robot.composite_controller
    if type(composite) is not CompositeController or len(robot.arms) != 1:
        return f"composite controller {type(composite).__name__} with arms {list(robot.arms)}"
    arm = robot.arms[0]
    for part, controller in composite.part_controllers.items():
        if not robot._enabled_parts.get(part, False):
            return f"part {part} disabled"
        if part == arm:
            if type(controller) is not OperationalSpaceController:
                return f"arm controller {type(controller).__name__}"
            if controller.interpolator_pos is not None or controller.interpolator_ori is not None:
                return "an OSC interpolator"
            if controller.num_ref_sites != 1:
                return "an OSC of several reference sites"
        elif part in composite.grippers:
            if type(controller) is not SimpleGripController or controller.interpolator is not None:
                return f"gripper controller {type(controller).__name__} (or its interpolator)"
        else:
            return f"part {part}"
    if arm not in composite.part_controllers:
        return "no arm controller"
    return None


class FastOSCStep:
    """``env.step(action)``'s effect on the simulation, for an env :func:`uncovered` accepts.

    robosuite's reset makes new controllers and ``reset_from_xml_string`` a new sim, so each step
    takes the env's current ones and re-reads the model's indices when the model changed.
    """

    def __init__(self, env: Any):
        self.env = env
        self.model: mujoco.MjModel | None = None
        self.substeps = int(env.control_timestep / env.model_timestep)  # as robosuite's loop counts them
        self.action_dim = int(env.action_dim)
        self.lite = bool(env.lite_physics)

    def _bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Indices of the arm's site, base site, joints and actuators in this model."""
        self.model, self.data = model, data
        robot, arm = self.robot, self.arm
        part = robot.arms[0]
        m = model
        self.site = m.site(arm.ref_name).id
        self.centre = m.site(f"{arm.naming_prefix}{arm.part_name}_center").id
        # a site on a body welded to the world has a zero Jacobian: its velocity is exactly zero
        self.centre_moves = int(m.body_weldid[m.site_bodyid[self.centre]]) != 0
        self.qpos_index = np.asarray(arm.qpos_index, dtype=np.intp)
        self.qvel_index = np.asarray(arm.qvel_index, dtype=np.intp)
        self.actuators = np.asarray(robot._ref_actuators_indexes_dict[part], dtype=np.intp)
        self.ctrl_low = m.actuator_ctrlrange[self.actuators, 0].copy()
        self.ctrl_high = m.actuator_ctrlrange[self.actuators, 1].copy()
        self.parts = {}
        for name in robot.composite_controller.part_controllers:
            index = np.asarray(robot._ref_actuators_indexes_dict[name], dtype=np.intp)
            self.parts[name] = index, m.actuator_ctrlrange[index, 0].copy(), m.actuator_ctrlrange[index, 1].copy()
        self._jacp, self._jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        self._jacp_c, self._jacr_c = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        self._full_m = np.zeros((m.nv, m.nv))
        self._zero3 = np.zeros(3)
        functions = mujoco_c_functions()
        self._c_functions = None if functions is None else np.array([functions[n] for n in _C_FUNCTIONS], np.int64)

    def step(self, action: np.ndarray) -> None:
        """One control step: the substeps of robosuite's ``env.step`` loop, the env's clock after it."""
        env = self.env
        if env.done:
            raise ValueError("executing action in terminated episode")
        action = np.asarray(action)
        assert len(action) == self.action_dim, (
            f"environment got invalid action dimension -- expected {self.action_dim}, got {len(action)}")
        self.robot = env.robots[0]
        self.arm = self.robot.composite_controller.part_controllers[self.robot.arms[0]]
        model, data = env.sim.model._model, env.sim.data._data
        if model is not self.model or data is not self.data:
            self._bind(model, data)
        env.timestep += 1
        first = mujoco.mj_step1 if self.lite else mujoco.mj_forward
        second = mujoco.mj_step2 if self.lite else mujoco.mj_step
        first(model, data)
        self._policy_substep(action)
        second(model, data)
        if self.substeps > 1:
            self._later_substeps(first, second)
        env.cur_time += env.control_timestep
        env.done = (env.timestep >= env.horizon) and not env.ignore_done

    def _policy_substep(self, action: np.ndarray) -> None:
        """The first substep's ``robot.control(action, policy_step=True)``: the goals set by robosuite's
        own ``set_goal`` (the arm's goal, the gripper's integrated command), the gripper's command by its
        own controller, the arm's torques by the kernel where the arm's robot state is the current one;
        else (the first step after a reset, whose state the controller cached then and still uses) by
        robosuite's ``run_controller``. The robot's ``recent_*`` buffers, read by Wipe alone, stay as
        the reset left them."""
        composite, arm, data = self.robot.composite_controller, self.arm, self.data
        composite.update_state()
        fresh = arm.new_update
        composite.set_goal(action)
        for part, controller in composite.part_controllers.items():
            if controller is not arm:
                index, low, high = self.parts[part]
                data.ctrl[index] = np.clip(controller.run_controller(), low, high)
        self._hold_goal()
        if fresh:
            self._substep_torques()
            arm.new_update = True
        else:
            data.ctrl[self.actuators] = np.clip(arm.run_controller(), self.ctrl_low, self.ctrl_high)

    def _hold_goal(self) -> None:
        """The arm's goal and gains the first substep set, for the later ones, as the kernel takes them."""
        arm = self.arm
        self._goal_pos = np.ascontiguousarray(arm.goal_pos, dtype=np.float64)
        self._goal_ori = np.ascontiguousarray(arm.goal_ori, dtype=np.float64)
        self._base_frame = arm.input_ref_frame == "base"
        self._kp = np.ascontiguousarray(arm.kp, dtype=np.float64)
        self._kd = np.ascontiguousarray(arm.kd, dtype=np.float64)
        self._uncoupling = bool(arm.uncoupling)
        self._initial_joint = np.ascontiguousarray(arm.initial_joint, dtype=np.float64)

    def _later_substeps(self, first: Any, second: Any) -> None:
        """Substeps 2 … S of the control step: in one compiled call where MuJoCo's C functions are
        reachable, else one by one."""
        m, d = self.model, self.data
        if self._c_functions is None:
            for _ in range(1, self.substeps):
                first(m, d)
                self._substep_torques()
                second(m, d)
            return
        _later_substeps(self.substeps - 1, self.lite, self._c_functions, m._address, d._address, self.site,
                        self.centre, self.centre_moves, self._jacp, self._jacr, self._jacp_c, self._jacr_c,
                        self._full_m, d.qM, d.qpos, d.qvel, d.qfrc_bias, d.site_xpos, d.site_xmat, self.qpos_index,
                        self.qvel_index, self._goal_pos, self._goal_ori, self._base_frame, self._kp, self._kd,
                        self._uncoupling, self._initial_joint, d.ctrl, self.actuators, self.ctrl_low,
                        self.ctrl_high)

    def _substep_torques(self) -> None:
        """The arm's actuator controls of this substep, written into ``data.ctrl``."""
        m, d = self.model, self.data
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self.site)
        mujoco.mj_fullM(m, self._full_m, d.qM)
        if self.centre_moves:
            mujoco.mj_jacSite(m, d, self._jacp_c, self._jacr_c, self.centre)
            base_vel_p, base_vel_r = np.dot(self._jacp_c, d.qvel), np.dot(self._jacr_c, d.qvel)
        else:
            base_vel_p, base_vel_r = self._zero3, self._zero3
        _osc_substep(self._jacp, self._jacr, self._full_m, d.qpos, d.qvel, d.qfrc_bias, d.site_xpos, d.site_xmat,
                     self.site, self.centre, base_vel_p, base_vel_r, self.qpos_index, self.qvel_index,
                     self._goal_pos, self._goal_ori, self._base_frame, self._kp, self._kd, self._uncoupling,
                     self._initial_joint, d.ctrl, self.actuators, self.ctrl_low, self.ctrl_high)


@numba.njit(cache=True)
def _osc_substep(jacp, jacr, full_m, qpos, qvel, qfrc_bias, site_xpos, site_xmat, site, centre, base_vel_p,
                 base_vel_r, qpos_index, qvel_index, goal_pos, goal_ori, base_frame, kp, kd, uncoupling,
                 initial_joint, ctrl, actuators, ctrl_low, ctrl_high):  # pragma: no cover - compiled
    """``Controller.update`` then ``OperationalSpaceController.run_controller`` (no interpolator) and
    the robot's clip to the actuators' ranges, operation by operation as robosuite computes them, so
    that the result is the same to the last bit (robosuite's own compiled helpers on operands of
    the layouts robosuite passes, the same BLAS products)."""
    n = qvel_index.size
    ref_pos = site_xpos[site].copy()
    ref_ori = site_xmat[site].reshape(3, 3).copy()
    ref_pos_vel = np.dot(jacp, qvel)
    ref_ori_vel = np.dot(jacr, qvel)
    j_pos, j_ori, j_full = np.empty((3, n)), np.empty((3, n)), np.empty((6, n))
    # Fortran order, as robosuite's ``full[idx, :][:, idx]`` leaves it: the products of the mass
    # matrix round by the operand's layout
    mass = np.empty((n, n)).T
    joint_pos, joint_vel = np.empty(n), np.empty(n)
    for j in range(n):
        for i in range(3):
            j_pos[i, j] = jacp[i, qvel_index[j]]
            j_ori[i, j] = jacr[i, qvel_index[j]]
            j_full[i, j] = j_pos[i, j]
            j_full[3 + i, j] = j_ori[i, j]
        for k in range(n):
            mass[j, k] = full_m[qvel_index[j], qvel_index[k]]
        joint_pos[j] = qpos[qpos_index[j]]
        joint_vel[j] = qvel[qvel_index[j]]
    origin_pos = site_xpos[centre].copy()
    origin_ori = site_xmat[centre].reshape(3, 3).copy()
    if base_frame:
        desired_pos = origin_pos + np.dot(origin_ori, goal_pos)
        desired_ori = np.dot(origin_ori, goal_ori)
    else:
        desired_pos, desired_ori = goal_pos.copy(), goal_ori.copy()
    ori_error = orientation_error(desired_ori, ref_ori)
    force = (desired_pos - ref_pos) * kp[0:3] + (-(ref_pos_vel - base_vel_p)) * kd[0:3]
    torque = ori_error * kp[3:6] + (-(ref_ori_vel - base_vel_r)) * kd[3:6]
    lambda_full, lambda_pos, lambda_ori, nullspace = opspace_matrices(mass, j_full, j_pos, j_ori)
    if uncoupling:
        wrench = np.concatenate((np.dot(lambda_pos, force), np.dot(lambda_ori, torque)))
    else:
        wrench = np.dot(lambda_full, np.concatenate((force, torque)))
    torques = np.dot(j_full.T, wrench)
    for j in range(n):
        torques[j] += qfrc_bias[qvel_index[j]]
    torques += nullspace_torques(mass, nullspace, initial_joint, joint_pos, joint_vel)
    for j in range(n):
        ctrl[actuators[j]] = min(max(torques[j], ctrl_low[j]), ctrl_high[j])


@numba.njit(cache=True)
def _later_substeps(count, lite, c_functions, model, data, site, centre, centre_moves, jacp, jacr, jacp_c, jacr_c,
                    full_m, qM, qpos, qvel, qfrc_bias, site_xpos, site_xmat, qpos_index, qvel_index, goal_pos,
                    goal_ori, base_frame, kp, kd, uncoupling, initial_joint, ctrl, actuators, ctrl_low,
                    ctrl_high):  # pragma: no cover - compiled
    """``count`` substeps of ``FastOSCStep._substep_torques`` between MuJoCo's two halves of a step,
    the MuJoCo calls by the addresses in ``c_functions`` (the order of :data:`_C_FUNCTIONS`) on the
    model's and data's own memory, which ``qpos`` … ``ctrl`` view."""
    step1, step2, forward, step, jac_site, full_matrix = (c_functions[0], c_functions[1], c_functions[2],
                                                         c_functions[3], c_functions[4], c_functions[5])
    zero3 = np.zeros(3)
    for _ in range(count):
        _c_call2(step1 if lite else forward, model, data)
        _c_call5(jac_site, model, data, jacp.ctypes.data, jacr.ctypes.data, np.int32(site))
        _c_call3(full_matrix, model, full_m.ctypes.data, qM.ctypes.data)
        if centre_moves:
            _c_call5(jac_site, model, data, jacp_c.ctypes.data, jacr_c.ctypes.data, np.int32(centre))
            base_vel_p, base_vel_r = np.dot(jacp_c, qvel), np.dot(jacr_c, qvel)
        else:
            base_vel_p, base_vel_r = zero3, zero3
        _osc_substep(jacp, jacr, full_m, qpos, qvel, qfrc_bias, site_xpos, site_xmat, site, centre, base_vel_p,
                     base_vel_r, qpos_index, qvel_index, goal_pos, goal_ori, base_frame, kp, kd, uncoupling,
                     initial_joint, ctrl, actuators, ctrl_low, ctrl_high)
        _c_call2(step2 if lite else step, model, data)


_LOGGED: set[tuple[str, str]] = set()


def fast_step_for(env: Any) -> FastOSCStep | None:
    """The fast step of ``env``, or None where robosuite's ``env.step`` stays (said once per env
    class and reason on stderr; not when :data:`STEP_ENV_VAR` asks for robosuite's path)."""
    if step_path() == "robosuite":
        return None
    reason = uncovered(env)
    if reason is None:
        return FastOSCStep(env)
    key = (type(env).__name__, reason)
    if key not in _LOGGED:
        _LOGGED.add(key)
        from gcl.console import log

        log(f"robosuite {key[0]}: stepping through robosuite's env.step (the fast OSC step does not cover {reason})")
    return None
