"""Peak memory of ``ingest`` (and optionally ``features``) against the episode count and frame size.

Each case writes a synthetic robomimic image file with h5py in the layout of
``tests/data/robomimic/lift/image_v141.hdf5`` (robomimic 0.3 / robosuite 1.4.1: ``env_args``,
``data/demo_N/{actions, states, rewards, dones, obs/*, next_obs/*}``, per-demo ``model_file`` and
``num_samples``, gzip-4 chunked images, ``mask/train`` and ``mask/valid``), built from that file's own
metadata, then runs ``gcl-pipeline ingest`` on it in a fresh subprocess and reads that process's peak
resident memory (``resource.getrusage``: its own and its children's ``ru_maxrss``). Nothing is
committed: the files live in a temporary folder removed at the end. Figures go to stdout and
``benchmarks/results/ingest_memory.json`` (gitignored).

    .venv/bin/python benchmarks/speed/ingest_memory.py [--episodes 25,50,100,200] [--steps 60]
        [--sizes 84] [--size-episodes 50] [--features EPOCHS]

The issue's target case is ``--episodes 200 --steps 60 --sizes 84`` (under 2 GiB peak). Memory
bounded by the episode shows as a peak that stays flat as episodes grow and grows with frame size.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
FIXTURE = ROOT / "tests" / "data" / "robomimic" / "lift" / "image_v141.hdf5"
RESULTS = ROOT / "benchmarks" / "results" / "ingest_memory.json"
IMAGE_CHUNK = (12, 21, 42, 2)  # robomimic's h5py chunking of 84x84 images, as in the fixture

# runs one stage in this fresh process and prints its peak resident memory (KiB on Linux)
PEAK = """
import resource, sys
from gcl.cli.main import main
code = main(sys.argv[1:])
own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print("PEAK_KIB", max(own, kids), flush=True)
sys.exit(code)
"""


def _frames(steps: int, size: int, phase: int) -> np.ndarray:
    """A moving square over a gradient: compresses and encodes like a camera view, not like noise."""
    y, x = np.mgrid[0:size, 0:size]
    base = np.stack([x * 255 // size, y * 255 // size, (x + y) * 127 // size], axis=-1).astype(np.uint8)
    out = np.repeat(base[None], steps, axis=0)
    side = max(4, size // 8)
    for t in range(steps):
        r = (3 * t + 7 * phase) % (size - side)
        c = (5 * t + 3 * phase) % (size - side)
        out[t, r:r + side, c:c + side] = (220, 40, 40)
    return out


def write_file(path: Path, demos: int, steps: int, size: int) -> None:
    """A robomimic image file of ``demos`` demos of ``steps`` steps at ``size``x``size``."""
    rng = np.random.default_rng(0)
    with h5py.File(FIXTURE, "r") as src, h5py.File(path, "w") as f:
        first = src["data/demo_1"]
        low = {k: first["obs"][k].shape[1:] for k in first["obs"] if k != "agentview_image"}
        states0 = first["states"][0]
        model = first.attrs["model_file"]
        data = f.create_group("data")
        data.attrs["env_args"] = src["data"].attrs["env_args"]
        chunk = tuple(min(c, s) for c, s in zip(IMAGE_CHUNK, (steps, size, size, 3), strict=True))
        for i in range(demos):
            g = data.create_group(f"demo_{i}")
            g.attrs["model_file"] = model
            g.attrs["num_samples"] = steps
            g.create_dataset("actions", data=rng.uniform(-1, 1, size=(steps, 7)))
            g.create_dataset("states", data=states0 + 1e-3 * rng.normal(size=(steps, states0.size)))
            g.create_dataset("rewards", data=np.eye(steps)[-1])
            g.create_dataset("dones", data=np.eye(steps, dtype=np.int64)[-1])
            frames = _frames(steps, size, i)
            for group in ("obs", "next_obs"):
                obs = g.create_group(group)
                obs.create_dataset("agentview_image", data=frames, chunks=chunk, compression="gzip",
                                   compression_opts=4)
                for k, shape in low.items():
                    obs.create_dataset(k, data=rng.normal(size=(steps, *shape)), compression="gzip",
                                       compression_opts=4)
        data.attrs["total"] = demos * steps
        names = [f"demo_{i}".encode() for i in range(demos)]
        f.create_dataset("mask/train", data=np.array(names[: demos - demos // 10]))
        f.create_dataset("mask/valid", data=np.array(names[demos - demos // 10:]))


def measure(args: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(peak resident memory in MiB, seconds) of one ``gcl-pipeline`` command in a fresh process."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", PEAK, *args], capture_output=True, text=True, env=env)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{done.stderr}")
    kib = int(next(line for line in done.stdout.splitlines() if line.startswith("PEAK_KIB")).split()[1])
    return kib / 1024, seconds


def run_case(work: Path, demos: int, steps: int, size: int, features: int, env: dict[str, str]) -> dict:
    src = work / f"image_{demos}x{steps}_{size}.hdf5"
    write_file(src, demos, steps, size)
    out = work / f"ds_{demos}x{steps}_{size}"
    peak, seconds = measure(["ingest", str(src), "--output", str(out)], env)
    row = {"episodes": demos, "steps": steps, "size": size, "frames": demos * steps,
           "file_mib": round(src.stat().st_size / 2**20, 1),
           "raw_image_mib": round(demos * steps * size * size * 3 / 2**20, 1),
           "ingest_peak_mib": round(peak, 1), "ingest_seconds": round(seconds, 1)}
    line = (f"{demos:4d} demos x {steps} steps {size:3d}x{size:<3d}  file {row['file_mib']:7.1f} MiB  "
            f"raw frames {row['raw_image_mib']:7.1f} MiB  ingest peak {peak:7.1f} MiB ({seconds:5.1f} s)")
    if features:
        fpeak, fseconds = measure(["features", str(out), "--output", str(work / f"f_{demos}_{size}"),
                                   "--training.epochs", str(features)], env)
        row.update(features_peak_mib=round(fpeak, 1), features_seconds=round(fseconds, 1))
        line += f"  features peak {fpeak:7.1f} MiB ({fseconds:5.1f} s)"
    print(line, flush=True)
    shutil.rmtree(out, ignore_errors=True)
    src.unlink()
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", default="25,50,100,200", help="episode counts at the first size")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--sizes", default="84", help="frame sizes (square), at --size-episodes episodes")
    parser.add_argument("--size-episodes", type=int, default=50)
    parser.add_argument("--features", type=int, default=0, metavar="EPOCHS",
                        help="also the features stage's peak, training its autoencoder for EPOCHS epochs (0: not run)")
    args = parser.parse_args()
    episodes = [int(e) for e in args.episodes.split(",") if e]
    sizes = [int(s) for s in args.sizes.split(",") if s]
    work = Path(tempfile.mkdtemp(prefix="gcl-ingest-memory-"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
           "HF_HOME": str(work / "hf"), "HF_LEROBOT_HOME": str(work / "hf" / "lerobot"), "HF_HUB_OFFLINE": "1",
           "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    rows = []
    try:
        cases = [(e, sizes[0]) for e in episodes] + [(args.size_episodes, s) for s in sizes[1:]]
        for demos, size in cases:
            rows.append(run_case(work, demos, args.steps, size, args.features, env))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if len(episodes) > 1:
        a, b = rows[0], rows[len(episodes) - 1]
        print(f"peak ratio {b['episodes']} / {a['episodes']} episodes: {b['ingest_peak_mib'] / a['ingest_peak_mib']:.2f} "
              f"(episodes ratio {b['episodes'] / a['episodes']:.0f})")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"machine": f"{os.cpu_count()} cores", "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
