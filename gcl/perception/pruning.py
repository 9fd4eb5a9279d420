"""Feature pruning (Finn et al. 2016, Sec. IV-B; GCL paper §6.2): keep the feature points that are
present (enough softmax mass near the expected point) and consistent (their track is predicted from
its past) on the training frames, and not a near-copy of a better kept point; of those, keep at most
``max_kept``, the ones that carry the condition first (their start position differs between the
demos by much more than they jitter), then the paper's lowest temporal noise; record why each
dropped point was dropped."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcl.perception.settings import PruningSettings


@dataclass(frozen=True)
class PointStatistics:
    """Per point, over the training frames."""

    present_fraction: np.ndarray  # (K,) fraction of frames with presence >= threshold
    prediction_error: np.ndarray  # (K,) constant-velocity prediction MSE / track variance
    std: np.ndarray  # (K,) sqrt of the summed x, y variance over all frames
    start_ratio: np.ndarray  # (K,) variance over the episodes of the first frame's point / prediction MSE


@dataclass(frozen=True)
class PruningResult:
    kept: np.ndarray  # (K,) bool
    reasons: dict[int, str]  # dropped point -> why (and notes for points kept by the min_kept rule)
    statistics: PointStatistics

    def to_json(self) -> dict:
        s = self.statistics
        return {
            "kept": [int(i) for i in np.flatnonzero(self.kept)],
            "dropped": {str(i): r for i, r in sorted(self.reasons.items()) if not self.kept[i]},
            "notes": {str(i): r for i, r in sorted(self.reasons.items()) if self.kept[i]},
            "present_fraction": [round(float(v), 6) for v in s.present_fraction],
            "prediction_error": [round(float(v), 6) for v in s.prediction_error],
            "std": [round(float(v), 6) for v in s.std],
            "start_ratio": [round(float(v), 6) for v in s.start_ratio],
        }


def point_statistics(
    points: np.ndarray, presence: np.ndarray, lengths: Sequence[int], settings: PruningSettings
) -> PointStatistics:
    """Statistics of points (N,K,2) and presence (N,K) of episodes of ``lengths`` (in order).

    ``start_ratio`` compares how far a point's position in the first frame of each episode spreads
    over the episodes with its frame-to-frame noise (the constant-velocity prediction MSE): the demos
    start from different conditions, so a point on what differs between them (an object's place, a
    target seen only by the camera) spreads at t = 0, while a point on what starts the same in every
    demo (a robot at its home pose, the background) does not, however much it moves later."""
    k = points.shape[1]
    present = (presence >= settings.presence_threshold).mean(axis=0) if len(points) else np.zeros(k)
    var = points.var(axis=0).sum(axis=-1) if len(points) else np.zeros(k)
    accel_sq, n = np.zeros(k), 0
    start, firsts = 0, []
    for t in lengths:
        f = points[start : start + t]
        start += t
        if t:
            firsts.append(f[0])
        if t >= 3:
            a = f[2:] - 2.0 * f[1:-1] + f[:-2]  # f_{t+1} - (f_t + (f_t - f_{t-1}))
            accel_sq += (a**2).sum(axis=-1).sum(axis=0)
            n += t - 2
    mse = accel_sq / max(n, 1)
    ratio = np.where(var > 0, mse / np.maximum(var, 1e-300), np.inf) if n else np.zeros(k)
    spread = np.stack(firsts).var(axis=0).sum(axis=-1) if len(firsts) > 1 else np.zeros(k)
    # A still point that differs between the demos has mse 0: it carries the condition best (inf).
    start_ratio = np.where(spread > 0, spread / np.maximum(mse, 1e-300), 0.0)
    return PointStatistics(present, ratio, np.sqrt(var), start_ratio)


def carries_condition(st: PointStatistics, settings: PruningSettings) -> np.ndarray:
    """(K,) whether each point carries the condition: its start spreads over the demos by at least
    ``min_start_ratio`` times its jitter (below that the spread is jitter at t = 0); none at 0."""
    return st.start_ratio >= settings.min_start_ratio if settings.min_start_ratio > 0 else np.zeros_like(st.std, bool)


def preference(st: PointStatistics, candidates: np.ndarray, settings: PruningSettings) -> np.ndarray:
    """``candidates`` best first: those that carry the condition (start spread / jitter at least
    ``min_start_ratio``) by that ratio, then the others by the lower prediction error (the paper's
    low temporal noise), then more often present, then the lower index."""
    condition = np.where(carries_condition(st, settings), st.start_ratio, 0.0)[candidates]
    return candidates[np.lexsort((candidates, -st.present_fraction[candidates],
                                  st.prediction_error[candidates], -condition))]


def track_distance(points: np.ndarray, i: int, j: int) -> float:
    """RMS distance sqrt(mean_t ||f_i,t - f_j,t||^2) between the tracks of points i and j (N,K,2)."""
    return float(np.sqrt(((points[:, i] - points[:, j]) ** 2).sum(axis=-1).mean())) if len(points) else 0.0


def drop_duplicates(points: np.ndarray, kept: np.ndarray, st: PointStatistics, settings: PruningSettings,
                    reasons: dict[int, str]) -> np.ndarray:
    """Drop (in ``kept``, in place) each kept point whose track stays within
    ``max_duplicate_distance`` of a better kept one: two such points feed the cost the same input
    twice. Better = earlier in :func:`preference`. Returns the (K,) mask of the points dropped as
    duplicates."""
    duplicate = np.zeros(len(kept), dtype=bool)
    if settings.max_duplicate_distance <= 0:
        return duplicate
    order = preference(st, np.flatnonzero(kept), settings)
    chosen: list[int] = []
    for i in order:
        near = [(track_distance(points, int(i), j), j) for j in chosen]
        close = [(d, j) for d, j in near if d <= settings.max_duplicate_distance]
        if close:
            d, j = min(close)
            kept[i], duplicate[i] = False, True
            reasons[int(i)] = (f"duplicate: track within {d:.2g} (RMS) of point {j} <= "
                               f"{settings.max_duplicate_distance:g} over the training frames")
        else:
            chosen.append(int(i))
    return duplicate


def prune_points(
    points: np.ndarray, presence: np.ndarray, lengths: Sequence[int], settings: PruningSettings
) -> PruningResult:
    """Decide the kept set: static, absent, inconsistent and duplicate points are dropped, then all
    but the ``max_kept`` best of the rest (:func:`preference`), each with the reason."""
    st = point_statistics(points, presence, lengths, settings)
    k = points.shape[1]
    kept = np.zeros(k, dtype=bool)
    reasons: dict[int, str] = {}
    # A point that carries the condition is not dropped as absent: the tracker takes every point's
    # first frame whatever its presence, and where such a point starts is what it carries (a small
    # target seen only by the camera spreads its softmax mass, yet its expected point follows it).
    condition = carries_condition(st, settings)
    for i in range(k):
        if st.std[i] < settings.min_std:
            reasons[i] = f"static: moves {st.std[i]:.2g} < {settings.min_std:g} over the training frames"
        elif st.present_fraction[i] < settings.min_present_fraction and not condition[i]:
            reasons[i] = (
                f"absent: presence >= {settings.presence_threshold:g} on {100 * st.present_fraction[i]:.0f}% "
                f"of frames < {100 * settings.min_present_fraction:.0f}%"
            )
        elif st.prediction_error[i] > settings.max_prediction_error:
            reasons[i] = (
                f"inconsistent: constant-velocity prediction error {st.prediction_error[i]:.3g} "
                f"x track variance > {settings.max_prediction_error:g}"
            )
        else:
            kept[i] = True
    duplicate = drop_duplicates(points, kept, st, settings, reasons)
    if settings.max_kept > 0:
        # Each kept point adds 4 inputs (x, y and their velocities) to the cost and the policy.
        ranked = preference(st, np.flatnonzero(kept), settings)
        for rank, i in enumerate(ranked[settings.max_kept:], settings.max_kept + 1):
            kept[i] = False
            reasons[int(i)] = (f"surplus: ranked {rank} of {len(ranked)} > max_kept={settings.max_kept} "
                               f"(start spread / jitter {st.start_ratio[i]:.3g}, prediction error "
                               f"{st.prediction_error[i]:.3g})")
    missing = min(settings.min_kept, k) - int(kept.sum())
    if missing > 0:
        # Rank the others: moving before static, duplicates last, then by prediction error, then by presence.
        order = np.lexsort((-st.present_fraction, st.prediction_error, duplicate, st.std < settings.min_std, kept))
        for i in order[:missing]:
            kept[i] = True
            reasons[int(i)] = f"kept although {reasons[int(i)]} (min_kept={settings.min_kept})"
    return PruningResult(kept, reasons, st)
