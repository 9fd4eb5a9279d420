"""What the paper-comparison benchmarks share: content-addressed stage runs, ``--train-set`` and the
seeds × conditions × methods grid run across processes."""

from __future__ import annotations

import json
import multiprocessing
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from datetime import date
from pathlib import Path

import gcl  # noqa: F401  (process defaults before numpy: one OpenBLAS thread, as the CLI runs)
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from gcl.pipelines.stages import Plan


REPO = Path(__file__).resolve().parents[2]


def commit() -> str:
    """``git rev-parse --short HEAD``, with ``-dirty`` when the working tree has changes."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()

    try:
        head = git("rev-parse", "--short", "HEAD")
        return head + ("-dirty" if git("status", "--porcelain") else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"


def provenance() -> dict[str, str]:
    """What a benchmark's JSON output opens with: the command that ran it, the commit and the date."""
    return {"command": " ".join([sys.executable, *sys.argv]), "commit": commit(), "date": str(date.today())}


def write_report(root: Path, name: str, args: object, result: dict, seconds: float, workers: int) -> None:
    """``root/name``: a paper benchmark's settings, result, wall time and load average (JSON), and one
    line on stderr saying so."""
    import os

    from gcl.files import write_json

    write_json(root / name, {"settings": vars(args) | {"output": str(root)}, **result,
                             "seconds": seconds, "load_average": os.getloadavg()})
    print(f"\nwrote {root / name} in {seconds:.0f} s ({workers} workers, load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)", file=sys.stderr)


def cached_stage(plan: Plan, root: Path) -> Path:
    """Run a planned stage into ``root/cache/<stage>/<key16>`` (reused when it is already there)."""
    from gcl.pipelines import stages  # here, not at the top: a grid worker imports this module first

    target = root / "cache" / plan.spec.name / plan.spec.key()[:16]
    return stages.execute(plan, target).path


def train_overrides(pairs: list[str]) -> dict:
    """``KEY=VALUE`` pairs as (nested) train settings: a dotted key names a table's setting
    (``ioc.lcr_weight=0`` → ``{"ioc": {"lcr_weight": 0}}``); a value is read as JSON, else kept as a string."""
    out: dict = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"--train-set: {pair!r}: expected KEY=VALUE")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        *tables, name = key.split(".")
        node = out
        for table in tables:
            node = node.setdefault(table, {})
        node[name] = parsed
    return out


def build_seconds(artifact: Path) -> float:
    """How long the stage that wrote ``artifact`` took to build (its manifest's timing, so a cache
    hit still reports what the stage costs)."""
    return float(json.loads((Path(artifact) / "manifest.json").read_text())["timings"]["seconds"])


def run_grid(fn: Callable[[dict], dict], jobs: list[dict], workers: int) -> list[dict]:
    """``fn(job)`` for every job, results in job order, on ``workers`` spawned processes (1: in this
    process). A job is one chain of :func:`cached_stage` calls whose stages are all seeded, so the
    results do not depend on ``workers`` or on the order the jobs finish in (the stages run torch on
    one thread themselves, so ``workers`` jobs use ``workers`` cores). Each finished job prints
    one line (its ``label``, wall time) on stderr; the first failure ends the running jobs and is raised."""
    workers = max(1, min(int(workers), len(jobs)))
    started = time.perf_counter()
    results: list[dict | None] = [None] * len(jobs)

    def done(i: int, result: dict, count: int) -> None:
        results[i] = result
        print(f"  [{count}/{len(jobs)}] {jobs[i].get('label', i)}: {result.get('seconds', 0):.0f} s "
              f"(grid {time.perf_counter() - started:.0f} s)", file=sys.stderr, flush=True)

    if workers == 1:
        for i, job in enumerate(jobs):
            done(i, fn(job), i + 1)
        return results  # type: ignore[return-value]
    context = multiprocessing.get_context("spawn")  # fresh interpreters: no forked MuJoCo/torch state
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
    # SIGTERM (kill, pkill) ends Python without unwinding: as an exception it reaches the clean-up
    # below, so the workers end with the grid instead of running on as orphans
    main_thread = threading.current_thread() is threading.main_thread()  # only it may set a handler
    previous = signal.signal(signal.SIGTERM, _exit_on_sigterm) if main_thread else None
    try:
        futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
        for count, future in enumerate(as_completed(futures), 1):
            done(futures[future], future.result(), count)
    except BaseException:
        # end the jobs still running (SIGTERM: a stage removes its partial work) rather than wait for them
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    pool.shutdown(wait=True)
    return results  # type: ignore[return-value]


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def same_run(a: str | Path, b: str | Path) -> bool:
    """Whether two train outputs hold the same history and the same controllers, bit for bit."""
    import numpy as np

    from gcl.files import read_arrays

    pa, pb = Path(a), Path(b)
    if json.loads((pa / "history.json").read_text()) != json.loads((pb / "history.json").read_text()):
        return False
    xa, xb = read_arrays(pa / "controllers.safetensors"), read_arrays(pb / "controllers.safetensors")
    return sorted(xa) == sorted(xb) and all(np.array_equal(xa[k], xb[k]) for k in xa)
