"""On reach_visual, the spatial autoencoder learns a feature point that sees the camera-only target
disk (paper §6.2).

Runs benchmarks/studies/reach_visual_features.py with the demo config's feature settings (16 points,
30 epochs, 4 demos at 64x64) and its held-out probe: start frames for 24 disk positions (the 4 train,
the 4 test and a 4x4 grid) encoded by the trained encoder. At t = 0 the arm has the same pose in every
frame, so a point whose x and y both follow the disk's pixel position across the 24 frames tracks the
disk. Measured on seeds 0-4 (benchmarks/README.md): the best point's held-out min |corr| over x and y
is 0.93, 0.79, 0.83, 0.99, 1.00, and the best kept point's on the 4 demo starts 0.65, 0.87, 0.62, 0.99,
1.00; the bounds below hold on every one of them. Pruning does not always keep the disk point (on
seeds 0-2 the best kept point's held-out min |corr| is 0.39-0.43): that is a result to improve, not
an invariant, so it is reported by the study, not asserted here.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "studies" / "reach_visual_features.py"


@pytest.mark.slow
def test_a_feature_point_tracks_the_target_disk(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--episodes", "4", "--epochs", "30", "--points", "16", "--seed", "0",
         "--probe", str(tmp_path / "probe.npz")],
        check=True, capture_output=True, text=True,
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert min(result["probe_best_any_abs_corr_xy"]) >= 0.75, result
    assert result["best_min_abs_corr"] >= 0.6, result
