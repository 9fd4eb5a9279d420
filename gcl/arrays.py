"""Trajectory arrays: the one shape check at the doors of the learners, and flat namespaced array dicts
(``prefix/name``) for one safetensors file per checkpoint or run."""

from __future__ import annotations

import numpy as np

from gcl.errors import UserError


def check_trajectories(X: np.ndarray, U: np.ndarray, where: str, dX: int | None = None, dU: int | None = None,
                       T: int | None = None, min_T: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """X (N,T,dX) and U (N,T,dU) as float64, finite, with at least one trajectory of ``min_T`` steps
    (and the given dX, dU, T), or a UserError naming ``where``, the episode and the field."""
    X = np.asarray(X, dtype=np.float64)
    U = np.asarray(U, dtype=np.float64)
    if X.ndim != 3 or U.ndim != 3 or X.shape[:2] != U.shape[:2] or X.shape[1] < min_T:
        steps = f", T ≥ {min_T}" if min_T > 1 else ""
        raise UserError(f"{where}: X/U: expected (N,T,dX) and (N,T,dU) with equal N and T{steps}, "
                        f"got {X.shape} and {U.shape}")
    if X.shape[0] == 0:
        raise UserError(f"{where}: X/U: no trajectories")
    for field, want, got in (("states", dX, X.shape[2]), ("actions", dU, U.shape[2]), ("states", T, X.shape[1])):
        if want is not None and got != want:
            raise UserError(f"{where}: {field}: shape {X.shape if field == 'states' else U.shape} does not match "
                            f"(T={T or 'any'}, dX={dX or 'any'}, dU={dU or 'any'})")
    for field, a in (("states", X), ("actions", U)):
        bad = ~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1)
        if bad.any():
            raise UserError(f"{where}: episode {int(np.flatnonzero(bad)[0])}: {field}: contains NaN or inf")
    return X, U


def prefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Namespace a dict of arrays as ``prefix/name`` for one flat safetensors file."""
    return {f"{prefix}/{k}": v for k, v in arrays.items()}


def unprefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Inverse of :func:`prefixed`: the arrays under ``prefix/``, with the prefix removed."""
    head = prefix + "/"
    return {k[len(head):]: v for k, v in arrays.items() if k.startswith(head)}
