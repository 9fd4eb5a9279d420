"""Ingest speed of every source, and how fast a dataset's frames decode.

For each source it writes a small real input with the real writers (the fixtures of
tests/datasets), ingests it, and prints frames/s and the share of the time spent in lerobot's
``save_episode`` (PNG -> h264 mp4 encoding, parquet, stats) and in ``add_frame`` (PNG writing).
Then it times ``load_dataset(...).load_frames(camera)`` against lerobot's
``LeRobotDataset(..., video_backend="pyav")[i]``. Figures go to stdout and
benchmarks/results/ingest_speed.json (gitignored).

    .venv/bin/python benchmarks/speed/ingest_speed.py [--sources robomimic,rosbag,lerobot,generate,robosuite]
        [--episodes 4] [--frames 100] [--size 84] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

_HF = tempfile.mkdtemp(prefix="gcl-bench-hf-")
os.environ.setdefault("HF_HOME", _HF)
os.environ.setdefault("HF_LEROBOT_HOME", os.path.join(_HF, "lerobot"))

import gcl  # noqa: E402,F401  (OSMesa, offline hub)
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "datasets"))
import conftest as fixtures  # noqa: E402  (the tests' small real writers)

from gcl.datasets import IngestSettings, ingest, load_dataset  # noqa: E402
from gcl.pipelines.generate import generate_demos  # noqa: E402

SOURCES = ("robomimic", "rosbag", "lerobot", "generate", "robosuite")


def _row(name: str, summary: dict) -> dict:
    s = summary["seconds"]
    row = {"source": name, "episodes": summary["episodes"], "frames": summary["frames"], "seconds": round(s, 3),
           "frames_per_s": round(summary["frames"] / s, 1), "save_episode_share": round(summary["encode_seconds"] / s, 3),
           "add_frame_share": round(summary["add_frame_seconds"] / s, 3)}
    print(f"{name:28s} {row['episodes']:3d} ep {row['frames']:5d} frames {s:7.2f} s {row['frames_per_s']:8.1f} frames/s"
          f"  save_episode {100 * row['save_episode_share']:5.1f} %  add_frame {100 * row['add_frame_share']:5.1f} %",
          flush=True)
    return row


def bench_robomimic(work: Path, args) -> tuple[dict, Path]:
    src = work / "robomimic.hdf5"
    fixtures.write_robomimic(src, lengths=(args.frames,) * args.episodes, size=args.size)
    out = work / "out_robomimic"
    return _row("robomimic", ingest(src, out, IngestSettings())), out


def bench_rosbag(work: Path, args) -> tuple[dict, Path]:
    folder = work / "bags"
    folder.mkdir()
    for e in range(args.episodes):
        fixtures.write_bag(folder / f"run{e}", kind="sqlite3", seconds=args.frames / 10, seed=e)
    out = work / "out_rosbag"
    return _row("rosbag (sqlite3, 2 cams)", ingest(folder, out, IngestSettings(image_size=(args.size, args.size)))), out


def bench_lerobot(work: Path, args, src: Path) -> tuple[dict, Path]:
    out = work / "out_lerobot"
    return _row("lerobot (copy of robomimic)", ingest(src, out, IngestSettings())), out


def bench_generate(work: Path, args) -> list[tuple[dict, Path]]:
    rows = []
    for task in ("nav2d", "reach_visual"):
        out = work / f"out_gen_{task}"
        try:
            summary = generate_demos(task, args.episodes, out, image_size=(args.size, args.size))
        except gcl.errors.UserError as exc:
            print(f"generate {task}: skipped ({exc})")
            continue
        rows.append((_row(f"generate {task}", summary), out))
    return rows


def bench_robosuite(work: Path, args) -> list[tuple[dict, Path]]:
    path, _ = fixtures.collect_robosuite(work, episodes=args.episodes, steps=args.frames, camera_obs=False)
    rows = []
    for workers, fast in ((1, True), (args.workers, True), (args.workers, False)):
        out = work / f"out_robosuite_{workers}_{fast}"
        opts = IngestSettings(image_size=(args.size, args.size), workers=workers, fast_render=fast)
        name = f"robosuite w={workers} {'fast' if fast else 'msaa+shadows'}"
        rows.append((_row(name, ingest(path, out, opts)), out))
    return rows


def bench_decode(root: Path) -> dict:
    """Whole-episode decoding: ours (one PyAV pass per file) vs lerobot's per-item pyav path."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = load_dataset(root)
    cam = ds.cameras[0]
    t0 = time.perf_counter()
    frames = ds.load_frames(cam)
    ours = time.perf_counter() - t0
    n = sum(len(f) for f in frames)
    lr = LeRobotDataset("bench/x", root=root, video_backend="pyav")
    k = min(n, 100)
    t0 = time.perf_counter()
    for i in range(k):
        lr[i]
    theirs = (time.perf_counter() - t0) / k
    row = {"frames": n, "load_frames_per_s": round(n / ours, 1), "lerobot_getitem_per_s": round(1 / theirs, 1)}
    print(f"decode {root.name}: load_frames {row['load_frames_per_s']} frames/s, "
          f"LeRobotDataset[i] (pyav) {row['lerobot_getitem_per_s']} frames/s", flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sources", default=",".join(SOURCES))
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--frames", type=int, default=100, help="frames per episode (bags: 10 Hz actions)")
    parser.add_argument("--size", type=int, default=84)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    torch.set_num_threads(1)
    import lerobot.datasets.lerobot_dataset  # noqa: F401  (import once, outside the timings)

    wanted = args.sources.split(",")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {args.episodes} episodes x "
          f"{args.frames} frames, {args.size}x{args.size}", flush=True)
    results: dict = {"args": vars(args), "load_average_start": os.getloadavg(), "ingest": [], "decode": []}
    with tempfile.TemporaryDirectory(prefix="gcl-bench-") as tmp:
        work = Path(tmp)
        done: list[tuple[dict, Path]] = []
        if "robomimic" in wanted or "lerobot" in wanted:
            done.append(bench_robomimic(work, args))
        if "rosbag" in wanted:
            done.append(bench_rosbag(work, args))
        if "lerobot" in wanted:
            done.append(bench_lerobot(work, args, done[0][1]))
        if "generate" in wanted:
            done += bench_generate(work, args)
        if "robosuite" in wanted:
            done += bench_robosuite(work, args)
        results["ingest"] = [row for row, _ in done]
        for row, out in done:
            if load_dataset(out).cameras and row["source"] in ("robomimic", "rosbag (sqlite3, 2 cams)"):
                results["decode"].append({"source": row["source"], **bench_decode(out)})
    results["load_average_end"] = os.getloadavg()
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    dest = Path(__file__).resolve().parents[1] / "results" / "ingest_speed.json"
    dest.parent.mkdir(exist_ok=True)
    dest.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
