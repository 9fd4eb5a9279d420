"""Checks on demonstrations before they are written (bad input -> one-line :class:`UserError`)."""

from __future__ import annotations

import numpy as np

from gcl.errors import UserError


def where(source: str, episode: str | int | None, field: str) -> str:
    """The ``file: episode E: field`` prefix every bad-input message starts with."""
    parts = [str(source)]
    if episode is not None:
        parts.append(f"episode {episode}")
    parts.append(field)
    return ": ".join(parts)


def check_finite(values: np.ndarray, source: str, episode: str | int | None, field: str) -> None:
    """Raise if ``values`` holds NaN or inf (the IOC objective, Eq. 1, is undefined on them)."""
    arr = np.asarray(values)
    if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
        bad = "NaN" if np.isnan(arr).any() else "inf"
        step = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise UserError(f"{where(source, episode, field)}: contains {bad} (first at step {step})")


def check_matrix(values: np.ndarray, source: str, episode: str | int | None, field: str) -> np.ndarray:
    """Return ``values`` as a finite float64 (T, d) array; 1-D input becomes (T, 1)."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where(source, episode, field)}: not numeric ({exc})") from None
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise UserError(f"{where(source, episode, field)}: expected a (T, d) array, got shape {arr.shape}")
    check_finite(arr, source, episode, field)
    return arr


def check_lengths(lengths: dict[str, int], source: str, episode: str | int | None) -> int:
    """Raise unless every per-step field of an episode has the same length T; return T."""
    distinct = set(lengths.values())
    if len(distinct) > 1:
        ref = next(iter(lengths))
        for name, n in lengths.items():
            if n != lengths[ref]:
                raise UserError(
                    f"{where(source, episode, name)}: length {n} differs from {ref} length {lengths[ref]}"
                )
    if not distinct or 0 in distinct:
        raise UserError(f"{where(source, episode, 'length')}: episode is empty")
    return distinct.pop()


def check_images(frames: np.ndarray, source: str, episode: str | int | None, field: str) -> np.ndarray:
    """Return ``frames`` as uint8 (T, H, W, 3) with even H and W (h264 yuv420p needs them)."""
    arr = np.asarray(frames)
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise UserError(f"{where(source, episode, field)}: expected (T, H, W, 3) RGB frames, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise UserError(f"{where(source, episode, field)}: expected uint8 frames, got {arr.dtype}")
    if arr.shape[1] % 2 or arr.shape[2] % 2:
        raise UserError(
            f"{where(source, episode, field)}: frame size {arr.shape[1]}x{arr.shape[2]} must be even for h264"
        )
    return arr
