"""Do the kept feature points of reach_visual see the target disk? (Finn et al. 2016, §6.2)

Generates ``--episodes`` expert demos of reach_visual (64x64 reachview frames), trains the spatial
autoencoder (features stage), and for each kept point prints |corr| over the episodes between its
x (y) coordinate at t = 0 and the target disk's pixel x (y) in the first frame (the centroid of the
red pixels). At t = 0 the arm has the same pose in every condition, so only a point that tracks the
disk can reach |corr| near 1.

    .venv/bin/python benchmarks/reach_visual_features.py --episodes 8 --epochs 10 --decoder-scale 0.5
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def disk_pixels(frames: list[np.ndarray]) -> np.ndarray:
    """(E, 2) centroid (x, y) of the red target pixels in each episode's first frame."""
    out = []
    for f in frames:
        a = f[0].astype(int)
        ys, xs = np.nonzero((a[..., 0] > 150) & (a[..., 1] < 80) & (a[..., 2] < 80))
        if len(xs) == 0:
            raise SystemExit("no red target pixels in a first frame")
        out.append((xs.mean(), ys.mean()))
    return np.asarray(out)


def tracking(features: dict[int, tuple[np.ndarray, np.ndarray]], disk: np.ndarray) -> np.ndarray:
    """(K_kept, 2) |corr| of each kept point's (x, y) at t = 0 with the disk's pixel (x, y)."""
    first = np.stack([features[e][0][0] for e in sorted(features)])  # (E, 2K)
    pts = first.reshape(len(first), -1, 2)
    out = np.zeros((pts.shape[1], 2))
    for k in range(pts.shape[1]):
        for d in range(2):
            v = pts[:, k, d]
            out[k, d] = 0.0 if v.std() < 1e-9 else abs(np.corrcoef(v, disk[:, d])[0, 1])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--decoder-scale", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dataset", type=Path, default=None, help="reuse a generated dataset")
    args = ap.parse_args()
    torch.set_num_threads(1)
    from gcl.datasets import load_dataset
    from gcl.perception import FeatureSettings, extract_features, read_features

    with tempfile.TemporaryDirectory() as tmp:
        ds = args.dataset
        if ds is None:
            ds = Path(tmp) / "ds"
            subprocess.run([sys.executable, "-m", "gcl.cli.main", "ingest", "--generate", "reach_visual",
                            "--episodes", str(args.episodes), "--image-size", "64x64", "--seed", str(args.seed),
                            "--output", str(ds)], check=True, stdout=subprocess.DEVNULL)
        frames = load_dataset(ds).load_frames("reachview")
        settings = FeatureSettings(points=args.points, epochs=args.epochs, seed=args.seed,
                                   decoder_scale=args.decoder_scale)
        start = time.perf_counter()
        summary = extract_features(ds, Path(tmp) / "features", settings)
        seconds = time.perf_counter() - start
        corr = tracking(read_features(Path(tmp) / "features"), disk_pixels(frames))
    best = corr.min(axis=1)
    print(json.dumps({
        "episodes": len(frames), "epochs": args.epochs, "points": args.points, "decoder_scale": args.decoder_scale,
        "kept": summary["kept"], "abs_corr_xy": [[round(float(c), 3) for c in r] for r in corr],
        "best_point": int(summary["kept"][int(best.argmax())]), "best_min_abs_corr": round(float(best.max()), 3),
        "reconstruction_last_epoch": summary["reconstruction_last_epoch"], "features_seconds": round(seconds, 1),
    }))


if __name__ == "__main__":
    main()
