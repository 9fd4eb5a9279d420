"""The benchmarks' statistics helper and process grid (benchmarks/common/stats.py,
benchmarks/common/bench_common.py).

The repository root goes on sys.path, as when a benchmark script runs by its path.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common.bench_common import run_grid  # noqa: E402
from benchmarks.common.stats import Interval, format_interval, separated, t_interval  # noqa: E402

# Student's t quantile t_{0.975, 4} from a printed table (e.g. NIST/SEMATECH e-Handbook, 1.3.6.7.2)
T_975_4 = 2.776


def test_t_interval_matches_the_textbook_formula() -> None:
    cell = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    half = T_975_4 * math.sqrt(2.5) / math.sqrt(5)  # s² = 2.5 for 1..5
    assert cell.mean == 3.0 and cell.n == 5
    assert cell.half_width == pytest.approx(half, rel=1e-3)
    assert (cell.low, cell.high) == pytest.approx((3.0 - cell.half_width, 3.0 + cell.half_width))


def test_one_seed_has_no_interval_and_bad_values_are_refused() -> None:
    cell = t_interval([0.25])
    assert cell.mean == 0.25 and cell.n == 1 and math.isnan(cell.low) and math.isnan(cell.high)
    assert format_interval(cell, scale=100, unit=" %", decimals=0) == "25 % (n=1)"
    with pytest.raises(ValueError, match="non-empty"):
        t_interval([])
    with pytest.raises(ValueError, match="non-finite"):
        t_interval([1.0, float("nan")])


def test_format_and_separation() -> None:
    assert format_interval(Interval(93.27, 90.0, 96.54, 5)) == "93.3 ± 3.3"
    assert format_interval(Interval(0.2254, 0.2, 0.2508, 5)) == "0.225 ± 0.025"
    assert format_interval(Interval(0.5, 0.4, 0.6, 5), scale=100, unit=" %", decimals=0) == "50 ± 10 %"
    assert format_interval(Interval(0.0, 0.0, 0.0, 5), scale=100, unit=" %", decimals=0) == "0 ± 0 %"
    assert separated(Interval(1.0, 0.9, 1.1, 5), Interval(2.0, 1.8, 2.2, 5))
    assert not separated(Interval(1.0, 0.5, 1.5, 5), Interval(2.0, 1.4, 2.6, 5))
    assert not separated(t_interval([1.0]), Interval(2.0, 1.8, 2.2, 5))  # no interval: nothing to tell apart


def test_grid_results_come_back_in_job_order_whatever_the_workers() -> None:
    jobs = [{"label": f"job {i}", "value": i * i} for i in range(5)]
    assert run_grid(dict, jobs, 2) == run_grid(dict, jobs, 1) == jobs  # dict(job): a copy of each job
    with pytest.raises(TypeError):
        run_grid(int, jobs[:2], 2)  # a failing job's error reaches the caller
