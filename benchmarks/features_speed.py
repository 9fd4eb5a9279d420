"""Speed of the deep spatial autoencoder on CPU: training frames/s and inference frames/s at 64x64
and 128x128, and the time of one live-frame FeatureTracker call (default architecture:
conv 64@7x7/2 -> 32@5x5 -> 16@5x5, 16 feature points, batch norm).

    .venv/bin/python benchmarks/features_speed.py [--threads 1] [--sizes 64 128] [--frames 128]

``--threads`` sets torch's intra-op thread count. Training always runs on one thread
(gcl.perception.training.single_thread: its result must not depend on the thread count), so the
thread count changes only the inference and tracker figures; to see what one thread costs in
training, run this script against the source of a commit before that change (PYTHONPATH=...).
Prints figures only; nothing here is a test.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from gcl.perception import AutoencoderSettings, AutoencoderTraining, FeatureTracker, train_autoencoder
from gcl.perception.encoder import encoder_from_model


def blob_frames(n: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """n frames (size x size) of a blob moving smoothly on a noisy background."""
    t = np.arange(n)
    cx = size * (0.5 + 0.3 * np.cos(2 * np.pi * t / n))
    cy = size * (0.5 + 0.3 * np.sin(4 * np.pi * t / n))
    yy, xx = np.mgrid[0:size, 0:size]
    blob = np.exp(-((xx[None] - cx[:, None, None]) ** 2 + (yy[None] - cy[:, None, None]) ** 2) / (2 * (size / 16) ** 2))
    gray = 200 * blob + rng.uniform(0, 40, size=blob.shape)
    return np.stack([gray, gray / 2, 255 - gray], axis=-1).clip(0, 255).astype(np.uint8)


def measure(size: int, frames: int, epochs: int, batch_size: int, calls: int, seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    episodes = [blob_frames(frames // 4, size, rng) for _ in range(4)]
    n = sum(len(e) for e in episodes)
    settings = AutoencoderSettings(image_size=(size, size))
    t0 = time.perf_counter()
    model, _ = train_autoencoder(episodes, settings, seed, AutoencoderTraining(epochs=epochs, batch_size=batch_size),
                                 progress=False)
    train_s = time.perf_counter() - t0
    encoder = encoder_from_model(model, np.ones(settings.points, dtype=bool), {})
    stacked = np.concatenate(episodes)
    encoder.encode(stacked[:16])  # warm-up
    t0 = time.perf_counter()
    encoder.encode(stacked)
    infer_s = time.perf_counter() - t0
    tracker = FeatureTracker(encoder, dt=0.05)
    tracker(stacked[0])
    times = []
    for i in range(calls):
        t0 = time.perf_counter()
        tracker(stacked[i % n])
        times.append(time.perf_counter() - t0)
    return {
        "train_fps": n * epochs / train_s,
        "infer_fps": n / infer_s,
        "tracker_ms_median": 1e3 * float(np.median(times)),
        "tracker_ms_p90": 1e3 * float(np.percentile(times, 90)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--frames", type=int, default=128, help="training frames per size")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--batch-size", type=int, default=AutoencoderTraining().batch_size)
    parser.add_argument("--calls", type=int, default=50, help="live FeatureTracker calls timed")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    load = os.getloadavg()
    print(f"torch {torch.__version__}, {args.threads} thread(s), {os.cpu_count()} CPUs, batch {args.batch_size}, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"{'size':>9} {'train frames/s':>15} {'infer frames/s':>15} {'tracker call ms (median, p90)':>30}")
    for size in args.sizes:
        r = measure(size, args.frames, args.epochs, args.batch_size, args.calls, args.seed)
        print(f"{size:>4}x{size:<4} {r['train_fps']:>15.1f} {r['infer_fps']:>15.1f} "
              f"{r['tracker_ms_median']:>18.2f}, {r['tracker_ms_p90']:.2f}")
    load = os.getloadavg()
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
