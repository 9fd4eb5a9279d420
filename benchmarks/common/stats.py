"""Mean and 95 % confidence interval of a benchmark cell over its seeds.

Each seed is one independent replicate of the whole protocol (its own demos, q_0, cost
initialisation and samples); a seed's value is its mean over the cell's conditions and rollouts,
so the seeds, not the rollouts, are the sample the interval is computed from. The interval is
Student's t: mean ± t_{(1+c)/2, n-1} · s / √n with s the sample standard deviation (ddof 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import gcl  # noqa: F401  (process defaults before numpy: one OpenBLAS thread, as the CLI runs)

import numpy as np
from scipy import stats as _scipy_stats

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Interval:
    """A cell: the mean over ``n`` seeds and its confidence interval [low, high] (NaN for n < 2)."""

    mean: float
    low: float
    high: float
    n: int
    confidence: float = CONFIDENCE

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2

    def to_json(self) -> dict[str, float | int]:
        return {"mean": self.mean, "low": self.low, "high": self.high, "n": self.n, "confidence": self.confidence}


def t_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> Interval:
    """Student-t interval of the mean of ``values`` (not clipped to the metric's range: a success
    rate's interval may reach past 100 %)."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ValueError("t_interval: expected a non-empty list of values")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"t_interval: non-finite value in {x.tolist()}")
    if not 0 < confidence < 1:
        raise ValueError(f"t_interval: confidence {confidence} is not in (0, 1)")
    mean = float(x.mean())
    if x.size < 2:
        return Interval(mean, math.nan, math.nan, 1, confidence)
    half = float(_scipy_stats.t.ppf((1 + confidence) / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return Interval(mean, mean - half, mean + half, int(x.size), confidence)


def separated(a: Interval, b: Interval) -> bool:
    """Whether the two intervals do not overlap (a conservative reading of "a differs from b")."""
    if math.isnan(a.low) or math.isnan(b.low):
        return False
    return a.high < b.low or b.high < a.low


def format_interval(cell: Interval, digits: int = 3, scale: float = 1.0, unit: str = "",
                    decimals: int | None = None) -> str:
    """``mean ± half-width`` with ``digits`` significant digits of the mean, or ``decimals`` places
    (the half-width to the same place); ``scale`` multiplies both (100 for a percentage)."""
    mean = cell.mean * scale
    if decimals is None:
        decimals = max(0, digits - 1 - int(math.floor(math.log10(abs(mean))))) if mean else digits - 1
    text = f"{mean:.{decimals}f}"
    if math.isnan(cell.low):
        return f"{text}{unit} (n=1)"
    return f"{text} ± {cell.half_width * scale:.{decimals}f}{unit}"
