"""On reach_visual, the features stage keeps a feature point that sees the camera-only target disk
(paper §6.2; Finn et al. 2016, Sec. IV-B pruning, docs/design.md §3).

Runs benchmarks/studies/reach_visual_features.py with the demo config's feature settings (16 points,
30 epochs, 4 demos at 64x64, the rest default: temperature 0.05, at most 4 points kept) and its
held-out probe: start frames for 24 disk positions (the 4 train, the 4 test and a 4x4 grid) encoded by
the trained encoder. At t = 0 the arm has the same pose in every frame, so a point whose x and y both
follow the disk's pixel position across the 24 frames tracks the disk. Pruning chooses the kept points
from the demo frames alone. Measured on seeds 0-9 (benchmarks/README.md), the best KEPT point's
held-out min |corr| over x and y: 0.997, 0.990, 0.995, 0.997, 0.995, 0.959, 0.997, 0.841, 0.996,
0.975, with 4 points kept on each. The bound below (0.75) holds on all ten with a margin of 0.09 on
the worst, so a machine whose float results send training down another path still passes unless it
lands on a seed worse than any measured; seed 0 itself is at 0.997.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "studies" / "reach_visual_features.py"


@pytest.mark.slow
def test_a_kept_point_tracks_the_target_disk(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--episodes", "4", "--epochs", "30", "--points", "16", "--seed", "0",
         "--threads", "1", "--probe", str(tmp_path / "probe.npz")],
        check=True, capture_output=True, text=True,
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert 1 <= len(result["kept"]) <= 4, result
    assert min(result["probe_best_abs_corr_xy"]) >= 0.75, result
