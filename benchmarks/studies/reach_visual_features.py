"""Do the kept feature points of reach_visual see the target disk? (Finn et al. 2016, §6.2)

Generates ``--episodes`` expert demos of reach_visual (64x64 reachview frames), trains the spatial
autoencoder (features stage), and for each kept point prints |corr| over the episodes between its
x (y) coordinate at t = 0 and the target disk's pixel x (y) in the first frame (the centroid of the
red pixels). At t = 0 the arm has the same pose in every condition, so only a point that tracks the
disk can reach |corr| near 1.

    .venv/bin/python benchmarks/studies/reach_visual_features.py --episodes 8 --epochs 10 --decoder-scale 0.5

The demo's features settings (gcl/configs/demo_vision.toml: 16 points, 30 epochs, the rest default) under
torch's default thread count:

    .venv/bin/python benchmarks/studies/reach_visual_features.py --episodes 4 --points 16 --epochs 30 --threads 2

``--threads`` sets torch's intra-op thread count around the whole stage (0: leave torch's default).

Generated demos cycle through reach_visual's 4 train targets, so the |corr| over the episodes rests
on 4 disk positions whatever ``--episodes`` is. ``--probe FILE.npz`` adds a held-out check: the
first frames (the arm at its start pose) rendered for the 4 train, the 4 test and a 4x4 grid of
disk positions (24 in all; rendered once and stored in FILE, reused when it exists), encoded with
the trained encoder; ``probe_best_abs_corr_xy`` is the best kept point's |corr| over those 24.
``--dump FILE.npz`` writes every point (kept or not) with its presence on the training frames, the
episode lengths and, with ``--probe``, every point on the probe frames: pruning rules
(``gcl.perception.prune_points`` with other ``PruningSettings``) compare on one trained encoder
without training again (docs/tuning.md, the pruning rows).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gcl  # noqa: F401  (process defaults before numpy: one OpenBLAS thread, as the CLI runs)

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


def probe_frames(path: Path, size: tuple[int, int] = (64, 64)) -> np.ndarray:
    """(24, H, W, 3) start-pose frames of reach_visual for the train, test and a 4x4 grid of targets;
    rendered once into ``path`` (npz), loaded from it afterwards."""
    if path.exists():
        return np.load(path)["frames"]
    from gcl.envs import get_task
    from gcl.envs.base import Condition
    from gcl.envs.reach_visual import CAMERA

    task = get_task("reach_visual")
    targets = [c.params["target"] for c in task.conditions("train") + task.conditions("test")]
    targets += [(float(x), float(y)) for x in np.linspace(-0.05, 0.15, 4) for y in np.linspace(-0.15, 0.15, 4)]
    frames = []
    for i, target in enumerate(targets):
        env = task.make_env(Condition(task.name, "probe", i, {"target": target}))
        try:
            env.reset()
            frames.append(env.render(CAMERA, *size))
        finally:
            env.close()
    out = np.stack(frames)
    np.savez_compressed(path, frames=out, targets=np.asarray(targets))
    return out


def abs_corr(points: np.ndarray, disk: np.ndarray) -> np.ndarray:
    """(K, 2) |corr| over samples of points (S, K, 2) with the disk's pixel (x, y) (S, 2)."""
    out = np.zeros((points.shape[1], 2))
    for k in range(points.shape[1]):
        for d in range(2):
            v = points[:, k, d]
            out[k, d] = 0.0 if v.std() < 1e-9 else abs(np.corrcoef(v, disk[:, d])[0, 1])
    return out


def tracking(features: dict[int, tuple[np.ndarray, np.ndarray]], disk: np.ndarray) -> np.ndarray:
    """(K_kept, 2) |corr| of each kept point's (x, y) at t = 0 with the disk's pixel (x, y)."""
    first = np.stack([features[e][0][0] for e in sorted(features)])  # (E, 2K)
    return abs_corr(first.reshape(len(first), -1, 2), disk)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--points", type=int, default=8)
    # None: FeatureSettings' default (what `gcl-pipeline features` uses when the config leaves it out).
    ap.add_argument("--decoder-scale", type=float, default=None)
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--slowness-weight", type=float, default=None)
    ap.add_argument("--temperature", type=float, default=None, help="initial softmax temperature")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (0: torch's default)")
    ap.add_argument("--dataset", type=Path, default=None, help="reuse a generated dataset")
    ap.add_argument("--probe", type=Path, default=None, help="held-out start frames (npz; rendered if absent)")
    ap.add_argument("--dump", type=Path, default=None, help="write every point (kept or not) and its presence on "
                    "the training frames, the episode lengths, the disk pixels and (with --probe) every point on "
                    "the probe frames to this npz, to compare pruning rules on one trained encoder")
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    threads = torch.get_num_threads()
    from gcl.datasets import load_dataset
    from gcl.perception import load_feature_encoder, read_features
    from gcl.pipelines.config import stage_settings
    from gcl.pipelines.features import extract_features

    with tempfile.TemporaryDirectory() as tmp:
        ds = args.dataset
        if ds is None:
            ds = Path(tmp) / "ds"
            subprocess.run([sys.executable, "-m", "gcl.cli.main", "ingest", "--generate", "reach_visual",
                            "--episodes", str(args.episodes), "--image-size", "64x64", "--seed", str(args.seed),
                            "--output", str(ds)], check=True, stdout=subprocess.DEVNULL)
        frames = load_dataset(ds).load_frames("reachview")
        def given(**values):  # a flag left out means the setting's own default
            return {k: v for k, v in values.items() if v is not None}

        settings = stage_settings("features", {
            "seed": args.seed,
            "autoencoder": given(points=args.points, decoder_scale=args.decoder_scale, temperature=args.temperature),
            "training": given(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                              slowness_weight=args.slowness_weight)})
        start = time.perf_counter()
        summary = extract_features(ds, Path(tmp) / "features", settings)
        seconds = time.perf_counter() - start
        corr = tracking(read_features(Path(tmp) / "features"), disk_pixels(frames))
        probe = None
        if args.probe is not None:
            shots = probe_frames(args.probe)
            encoder = load_feature_encoder(Path(tmp) / "features")
            probe_points = encoder.encode(shots).reshape(len(shots), -1, 2)
            probe_disk = disk_pixels([f[None] for f in shots])
            every = abs_corr(probe_points, probe_disk)
            probe = every[encoder.kept]
        if args.dump is not None:
            encoder = load_feature_encoder(Path(tmp) / "features")
            points, presence = encoder.encode_with_presence(np.concatenate(frames))
            extra_arrays = {"probe_points": probe_points, "probe_disk": probe_disk} if probe is not None else {}
            np.savez_compressed(args.dump, points=points.reshape(len(points), -1, 2), presence=presence,
                                lengths=np.asarray([len(f) for f in frames]), disk=disk_pixels(frames),
                                kept=encoder.kept, **extra_arrays)
    best = corr.min(axis=1)
    if probe is not None:
        probe_best = probe[int(probe.min(axis=1).argmax())]
        extra = {"probe_abs_corr_xy": [[round(float(c), 3) for c in r] for r in probe],
                 "probe_best_point": int(summary["kept"][int(probe.min(axis=1).argmax())]),
                 "probe_best_abs_corr_xy": [round(float(c), 3) for c in probe_best],
                 # over every point, kept or pruned: is a tracking point lost to pruning?
                 "probe_best_any_point": int(every.min(axis=1).argmax()),
                 "probe_best_any_abs_corr_xy": [round(float(c), 3) for c in every[int(every.min(axis=1).argmax())]],
                 "probe_best_any_dropped": summary["dropped"].get(int(every.min(axis=1).argmax()))}
    else:
        extra = {}
    print(json.dumps({
        "episodes": len(frames), "epochs": args.epochs, "points": args.points, "decoder_scale": settings.autoencoder.decoder_scale,
        "batch_size": settings.training.batch_size, "lr": settings.training.lr,
        "slowness_weight": settings.training.slowness_weight, "temperature": settings.autoencoder.temperature, "seed": args.seed, "threads": threads,
        "load_average": round(os.getloadavg()[0], 2),
        "kept": summary["kept"], "abs_corr_xy": [[round(float(c), 3) for c in r] for r in corr],
        "best_point": int(summary["kept"][int(best.argmax())]), "best_min_abs_corr": round(float(best.max()), 3),
        "best_abs_corr_xy": [round(float(c), 3) for c in corr[int(best.argmax())]],
        "reconstruction_last_epoch": summary["reconstruction_last_epoch"], "features_seconds": round(seconds, 1),
        **extra,
    }))


if __name__ == "__main__":
    main()
