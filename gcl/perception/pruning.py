"""Feature pruning (Finn et al. 2016, Sec. IV-B): keep the feature points that are present (enough
softmax mass near the expected point) and consistent (their track is predicted from its past) on the
training frames, and not a near-copy of a better kept point; record why each dropped point was dropped."""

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
        }


def point_statistics(
    points: np.ndarray, presence: np.ndarray, lengths: Sequence[int], settings: PruningSettings
) -> PointStatistics:
    """Statistics of points (N,K,2) and presence (N,K) of episodes of ``lengths`` (in order)."""
    k = points.shape[1]
    present = (presence >= settings.presence_threshold).mean(axis=0) if len(points) else np.zeros(k)
    var = points.var(axis=0).sum(axis=-1) if len(points) else np.zeros(k)
    accel_sq, n = np.zeros(k), 0
    start = 0
    for t in lengths:
        f = points[start : start + t]
        start += t
        if t >= 3:
            a = f[2:] - 2.0 * f[1:-1] + f[:-2]  # f_{t+1} - (f_t + (f_t - f_{t-1}))
            accel_sq += (a**2).sum(axis=-1).sum(axis=0)
            n += t - 2
    mse = accel_sq / max(n, 1)
    ratio = np.where(var > 0, mse / np.maximum(var, 1e-300), np.inf) if n else np.zeros(k)
    return PointStatistics(present, ratio, np.sqrt(var))


def track_distance(points: np.ndarray, i: int, j: int) -> float:
    """RMS distance sqrt(mean_t ||f_i,t - f_j,t||^2) between the tracks of points i and j (N,K,2)."""
    return float(np.sqrt(((points[:, i] - points[:, j]) ** 2).sum(axis=-1).mean())) if len(points) else 0.0


def drop_duplicates(points: np.ndarray, kept: np.ndarray, st: PointStatistics, settings: PruningSettings,
                    reasons: dict[int, str]) -> np.ndarray:
    """Drop (in ``kept``, in place) each kept point whose track stays within
    ``max_duplicate_distance`` of a better kept one: two such points feed the cost the same input
    twice. Better = lower constant-velocity prediction error, then more often present, then the
    lower index. Returns the (K,) mask of the points dropped as duplicates."""
    duplicate = np.zeros(len(kept), dtype=bool)
    if settings.max_duplicate_distance <= 0:
        return duplicate
    candidates = np.flatnonzero(kept)
    order = candidates[np.lexsort((candidates, -st.present_fraction[candidates], st.prediction_error[candidates]))]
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
    """Decide the kept set: static, absent, inconsistent and duplicate points are dropped, with the reason."""
    st = point_statistics(points, presence, lengths, settings)
    k = points.shape[1]
    kept = np.zeros(k, dtype=bool)
    reasons: dict[int, str] = {}
    for i in range(k):
        if st.std[i] < settings.min_std:
            reasons[i] = f"static: moves {st.std[i]:.2g} < {settings.min_std:g} over the training frames"
        elif st.present_fraction[i] < settings.min_present_fraction:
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
    missing = min(settings.min_kept, k) - int(kept.sum())
    if missing > 0:
        # Rank the others: moving before static, duplicates last, then by prediction error, then by presence.
        order = np.lexsort((-st.present_fraction, st.prediction_error, duplicate, st.std < settings.min_std, kept))
        for i in order[:missing]:
            kept[i] = True
            reasons[int(i)] = f"kept although {reasons[int(i)]} (min_kept={settings.min_kept})"
    return PruningResult(kept, reasons, st)
