"""ROS message → numpy: JointState, Float64MultiArray, Twist vectors and Image/CompressedImage frames."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from gcl.errors import UserError

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT_ARRAY = "std_msgs/msg/Float64MultiArray"
TWIST = "geometry_msgs/msg/Twist"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
STATE_TYPES = (JOINT_STATE,)
ACTION_TYPES = (FLOAT_ARRAY, JOINT_STATE, TWIST)
IMAGE_TYPES = (IMAGE, COMPRESSED)
_TWIST_NAMES = ["linear.x", "linear.y", "linear.z", "angular.x", "angular.y", "angular.z"]
_CHANNELS = {"rgb8": (3, None), "bgr8": (3, cv2.COLOR_BGR2RGB), "rgba8": (4, cv2.COLOR_RGBA2RGB),
             "bgra8": (4, cv2.COLOR_BGRA2RGB), "mono8": (1, cv2.COLOR_GRAY2RGB), "8UC3": (3, None),
             "8UC1": (1, cv2.COLOR_GRAY2RGB)}


def vector_layout(msg: Any, msgtype: str, role: str) -> list[str]:
    """Names of the vector a message of ``msgtype`` gives for ``role`` ("state" or "action")."""
    if msgtype == TWIST:
        return list(_TWIST_NAMES)
    if msgtype == FLOAT_ARRAY:
        return [f"{role}_{i}" for i in range(len(msg.data))]
    names = [str(n) for n in msg.name] or [f"joint_{i}" for i in range(len(msg.position))]
    if role == "action":
        return names
    out = [f"{n}.pos" for n in names]
    if len(msg.velocity):
        out += [f"{n}.vel" for n in names]
    return out


def message_vector(msg: Any, msgtype: str, role: str, joints: list[str] | None) -> np.ndarray:
    """The numeric vector of one message; JointState rows are reordered to ``joints``."""
    if msgtype == TWIST:
        return np.array([msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z])
    if msgtype == FLOAT_ARRAY:
        return np.asarray(msg.data, dtype=np.float64)
    names = [str(n) for n in msg.name]
    pos = np.asarray(msg.position, dtype=np.float64)
    vel = np.asarray(msg.velocity, dtype=np.float64)
    if joints is not None and names and names != joints:
        try:
            order = [names.index(j) for j in joints]
        except ValueError as exc:
            raise ValueError(f"joint {str(exc).split()[0]} missing from message") from None
        pos = pos[order]
        vel = vel[order] if len(vel) else vel
    return pos if role == "action" else np.concatenate([pos, vel])


def message_image(msg: Any, msgtype: str, where: str) -> np.ndarray:
    """An (H, W, 3) uint8 RGB frame from Image (rgb8/bgr8/rgba8/bgra8/mono8) or CompressedImage."""
    if msgtype == COMPRESSED:
        frame = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if frame is None:
            raise UserError(f"{where}: format {msg.format!r}: cannot decode compressed image")
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    encoding = str(msg.encoding)
    if encoding not in _CHANNELS:
        raise UserError(f"{where}: encoding {encoding!r} unknown (supported: {', '.join(_CHANNELS)})")
    channels, conversion = _CHANNELS[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * channels or data.size < h * step:
        raise UserError(f"{where}: data: {data.size} bytes too few for {h}x{w} {encoding} (step {step})")
    frame = data[: h * step].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    return np.ascontiguousarray(frame if conversion is None else cv2.cvtColor(frame, conversion))
