"""Speed of the deep spatial autoencoder on CPU: training frames/s and inference frames/s at 64x64
and 128x128, and, side by side per live frame, a plain forward pass of the encoder module
(``encoder(x)`` on a prepared float tensor, under ``torch.no_grad``) against a live FeatureTracker
call (uint8 frame in, presence-gated points and velocities out) without and with the Kalman filter
(default architecture: conv 64@7x7/2 -> 32@5x5 -> 16@5x5, 16 feature points, batch norm).
The three per-frame timings alternate call by call, so load on the machine hits them alike; each
figure is the lowest of five block medians.

    .venv/bin/python benchmarks/speed/features_speed.py [--threads 1] [--sizes 64 128] [--frames 128]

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

from gcl.perception import AutoencoderSettings, AutoencoderTraining, FeatureTracker, TrackingSettings, train_autoencoder
from gcl.perception.encoder import encoder_from_model
from gcl.perception.frames import prepare_frames, to_input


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
    module = encoder.modules[0]
    prepared = [to_input(prepare_frames(stacked[i : i + 1], settings.image_size)) for i in range(min(n, calls))]
    trackers = {"unfiltered": FeatureTracker(encoder, 0.05, TrackingSettings(kalman=False)),
                "filtered": FeatureTracker(encoder, 0.05, TrackingSettings(kalman=True))}

    def plain(i: int) -> None:
        with torch.no_grad():
            module(prepared[i % len(prepared)])

    calls_by_name = {"plain": plain, **{k: (lambda i, t=t: t(stacked[i % n])) for k, t in trackers.items()}}
    for f in calls_by_name.values():  # warm-up
        for i in range(5):
            f(i)
    times: dict[str, list[float]] = {k: [] for k in calls_by_name}
    for i in range(calls):
        for name, f in calls_by_name.items():
            t0 = time.perf_counter()
            f(i)
            times[name].append(time.perf_counter() - t0)
    # the lowest of 5 block medians: a block that the machine's other load slowed is passed over
    blocks = max(1, min(5, calls // 20))
    med = {k: 1e3 * min(float(np.median(b)) for b in np.array_split(np.asarray(v), blocks)) for k, v in times.items()}
    return {
        "train_fps": n * epochs / train_s,
        "infer_fps": n / infer_s,
        "plain_ms": med["plain"],
        "unfiltered_ms": med["unfiltered"],
        "filtered_ms": med["filtered"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--frames", type=int, default=128, help="training frames per size")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--batch-size", type=int, default=AutoencoderTraining().batch_size)
    parser.add_argument("--calls", type=int, default=300, help="per-frame calls timed of each kind")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    load = os.getloadavg()
    print(f"torch {torch.__version__}, {args.threads} thread(s), {os.cpu_count()} CPUs, batch {args.batch_size}, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"{'size':>9} {'train frames/s':>15} {'infer frames/s':>15} {'plain fwd ms':>13} "
          f"{'live, no filter ms':>19} {'live, Kalman ms':>16} {'no filter/plain':>16} {'Kalman/plain':>13} "
          f"{'Kalman/no filter':>17}")
    for size in args.sizes:
        r = measure(size, args.frames, args.epochs, args.batch_size, args.calls, args.seed)
        print(f"{size:>4}x{size:<4} {r['train_fps']:>15.1f} {r['infer_fps']:>15.1f} {r['plain_ms']:>13.3f} "
              f"{r['unfiltered_ms']:>19.3f} {r['filtered_ms']:>16.3f} {r['unfiltered_ms'] / r['plain_ms']:>16.2f} "
              f"{r['filtered_ms'] / r['plain_ms']:>13.2f} {r['filtered_ms'] / r['unfiltered_ms']:>17.2f}")
    load = os.getloadavg()
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
