"""Reliability of the stages as processes: --force never deletes what is not its own artifact, an
output never overlaps an input, what a killed run left is swept (only where no live run holds it),
SIGTERM takes Ctrl-C's path, two ``run``s at once on one output both finish, ``--resume`` keeps
the work when only ``iterations`` grew, and metadata paths and repo ids stay where they belong.

Real processes and real signals throughout; nothing of the libraries is mocked.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from gcl.datasets.reader import load_dataset
from gcl.datasets.schema import Episode
from gcl.datasets.writer import DatasetSpec, write_dataset
from gcl.errors import Terminated, UserError, check_terminated, clear_terminated, terminate
from gcl.files import staged_directory, staging_leftovers, sweep_orphans, write_json
from gcl.pipelines.cache import MANIFEST, StageSpec, content_hash, run_stage

# flags of a short nav2d train run (about 1 s an iteration on 2 loaded cores)
TRAIN = ["--task", "nav2d", "--gps.conditions", "0", "--gps.hidden", "64,64", "--gps.steps", "100",
         "--conditions", "0", "--samples-per-iter", "5", "--ioc-steps", "60", "--seed", "3"]

RUN_CONFIG = """
seed = 0
[ingest]
generate = "nav2d"
episodes = 1
[train]
task = "nav2d"
conditions = [0]
iterations = {iterations}
samples_per_iter = 5
ioc_steps = {ioc_steps}
[train.gps]
conditions = 0
hidden = [64, 64]
steps = 100
[eval]
rollouts = 1
"""


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "gcl.cli.main", *args]


def _cli(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(_cmd(*args), capture_output=True, text=True, timeout=timeout, cwd=cwd)


def _start(*args: str, cwd: Path | None = None) -> subprocess.Popen:
    return subprocess.Popen(_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd)


def _wait_for(proc: subprocess.Popen, found: Callable[[], object], timeout: float = 240) -> object:
    """Poll until ``found()`` is truthy while ``proc`` runs; fail if it ends first or time runs out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        hit = found()
        if hit:
            return hit
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the process ended (rc {proc.returncode}) before it could be stopped: {err[-2000:]}")
        time.sleep(0.02)
    proc.kill()
    proc.communicate()
    pytest.fail("timed out waiting for the process")


def _stop(proc: subprocess.Popen, sig: int, timeout: float = 120) -> tuple[str, str]:
    proc.send_signal(sig)
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"the process did not end within {timeout} s of signal {sig}")


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _partials(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if ".partial-" in p.name) if folder.is_dir() else []


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two nav2d expert demonstrations, written by ``gcl-pipeline ingest --generate``."""
    root = tmp_path_factory.mktemp("demos") / "nav2d"
    out = _cli("ingest", "--generate", "nav2d", "--episodes", "2", "--output", str(root))
    assert out.returncode == 0, out.stderr
    return root


class Builder:
    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, work: Path) -> dict:
        self.calls += 1
        work.mkdir()
        (work / "out.txt").write_text(f"build {self.calls}")
        return {}


# --- 2. --force replaces only its own stage's artifact or an empty folder ----------------------------------------


def test_force_on_a_folder_that_is_not_an_artifact_is_one_line_and_touches_nothing(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "data.bin").write_bytes(b"\x00\x01")
    before = _snapshot(tmp_path)
    out = _cli("ingest", "--generate", "nav2d", "--episodes", "1", "--output", ".", "--force", cwd=tmp_path)
    assert out.returncode == 1
    line = _one_line(out.stderr)
    assert "--force replaces only an artifact of the ingest stage or an empty folder" in line
    assert _snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "sub"]


def test_force_replaces_its_own_stages_artifact_or_an_empty_folder_only(tmp_path: Path) -> None:
    run_stage(StageSpec("demo", {"a": 1}), tmp_path / "art", Builder())
    again = run_stage(StageSpec("demo", {"a": 2}), tmp_path / "art", Builder(), force=True)
    assert not again.cached and json.loads((tmp_path / "art" / MANIFEST).read_text())["settings"] == {"a": 2}
    (tmp_path / "empty").mkdir()
    run_stage(StageSpec("demo", {"a": 1}), tmp_path / "empty", Builder(), force=True)
    assert (tmp_path / "empty" / "out.txt").is_file()
    with pytest.raises(UserError, match="this is an artifact of the 'demo' stage, so nothing was changed"):
        run_stage(StageSpec("other", {"a": 1}), tmp_path / "art", Builder(), force=True)
    (tmp_path / "file.txt").write_text("mine")
    with pytest.raises(UserError, match="not a folder"):
        run_stage(StageSpec("demo", {"a": 1}), tmp_path / "file.txt", Builder(), force=True)
    assert (tmp_path / "file.txt").read_text() == "mine"
    assert json.loads((tmp_path / "art" / MANIFEST).read_text())["stage"] == "demo"
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name or ".old-" in p.name]


def test_an_output_overlapping_an_input_is_refused_before_any_work(demos: Path, tmp_path: Path) -> None:
    before = content_hash(demos)
    files = _snapshot(demos)
    cases = [
        ("train", "--demos", str(demos), "--output", str(demos), "--force", *TRAIN),  # equal: its own input
        ("train", "--demos", str(demos), "--output", str(demos / "run"), *TRAIN),  # inside the input
        ("train", "--demos", str(demos), "--output", str(demos.parent), "--force", *TRAIN),  # holds the input
        ("features", str(demos), "--output", str(demos / "features")),
        ("ingest", str(demos), "--output", str(demos / "copy")),
        ("eval", str(demos), "--output", str(demos), "--force"),
    ]
    for args in cases:
        out = _cli(*args)
        assert out.returncode == 1, (args, out.stderr)
        line = _one_line(out.stderr)
        assert "the input" in line and "choose an output folder apart from the inputs" in line, line
    assert content_hash(demos) == before and _snapshot(demos) == files
    assert sorted(p.name for p in demos.parent.iterdir()) == ["nav2d"]  # no lock file, no staging left


# --- 3. what killed runs leave is swept; SIGTERM is handled like Ctrl-C ------------------------------------------


def test_leftovers_of_a_sigkilled_ingest_are_swept_by_the_next_run_on_the_target(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _start("ingest", "--generate", "nav2d", "--episodes", "20", "--output", str(out))
    _wait_for(proc, lambda: _partials(tmp_path))
    _stop(proc, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    left = _partials(tmp_path)
    assert left and not out.exists()
    (tmp_path / ".out.old-0123456789abcdef").mkdir()  # as a kill during an artifact swap leaves it
    (tmp_path / ".out.old-0123456789abcdef" / "x").write_text("old")
    done = _cli("ingest", "--generate", "nav2d", "--episodes", "1", "--output", str(out))
    assert done.returncode == 0, done.stderr
    assert load_dataset(out).episodes
    assert staging_leftovers(out) == [] and not _partials(tmp_path)


_HOLDER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from gcl.files import staged_directory, target_lock

    target, mode = Path(sys.argv[1]), sys.argv[2]
    if mode == "lock":
        with target_lock(target):
            print("held", flush=True)
            time.sleep(120)
    else:
        with staged_directory(target) as work:
            work.mkdir()
            print("held", flush=True)
            time.sleep(120)
    """
)


@pytest.mark.parametrize("mode", ["lock", "staged"])
def test_only_leftovers_that_no_live_run_holds_are_swept(tmp_path: Path, mode: str) -> None:
    script = tmp_path / "holder.py"
    script.write_text(_HOLDER)
    target = tmp_path / "art"
    if mode == "lock":
        (tmp_path / ".art.partial-0123456789abcdef").mkdir()  # being built by the live holder
    holder = subprocess.Popen([sys.executable, str(script), str(target), mode], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        live = staging_leftovers(target)
        assert len(live) == 1
        assert sweep_orphans(target) in (None, [])  # a live holder: nothing swept
        assert staging_leftovers(target) == live
    finally:
        holder.kill()
        holder.communicate()
    assert sweep_orphans(target) == live  # its holder is dead: an orphan now
    assert staging_leftovers(target) == [] and not target.exists()


def test_sigterm_during_ingest_is_handled_like_ctrl_c(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _start("ingest", "--generate", "nav2d", "--episodes", "20", "--output", str(out))
    _wait_for(proc, lambda: _partials(tmp_path))
    _, err = _stop(proc, signal.SIGTERM)
    assert proc.returncode == 143
    assert "terminated; nothing half-written was left in place" in _last_line(err)
    assert not out.exists() and not _partials(tmp_path)


class _DropsTerminated:
    """Raises a SIGTERM's exception from ``__del__``, where Python drops it (an "unraisable"): the way
    a SIGTERM that lands while the garbage collector runs a dataset writer's finaliser is lost."""

    def __del__(self) -> None:
        terminate()


@pytest.fixture
def quiet_unraisable():
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    yield
    sys.unraisablehook = hook
    clear_terminated()


def test_a_sigterm_python_drops_in_a_del_still_stops_every_commit(tmp_path: Path, quiet_unraisable) -> None:
    with pytest.raises(Terminated):
        with staged_directory(tmp_path / "out") as target:
            target.mkdir()
            (target / "part.txt").write_text("x")
            _DropsTerminated()  # freed at once: its exception is dropped, the block goes on
            (target / "more.txt").write_text("y")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(Terminated):
        write_json(tmp_path / "report.json", {"a": 1})
    assert list(tmp_path.iterdir()) == []

    def build(work: Path) -> dict:
        work.mkdir()
        _DropsTerminated()
        return {}

    with pytest.raises(Terminated):
        run_stage(StageSpec("demo", {"a": 1}), tmp_path / "art", build)
    assert [p.name for p in tmp_path.iterdir()] == []  # no artifact, no lock file
    clear_terminated()
    write_json(tmp_path / "report.json", {"a": 1})  # forgotten: commits go through again
    assert (tmp_path / "report.json").is_file()


def test_the_cli_exits_143_for_a_sigterm_that_python_dropped(tmp_path: Path, quiet_unraisable,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    from gcl.cli import main as cli

    def dispatch(args):
        _DropsTerminated()  # after the last commit point of the command
        return 0

    monkeypatch.setattr(cli, "_dispatch", dispatch)
    assert cli.main(["eval", str(tmp_path)]) == 143
    check_terminated()  # main forgets it on return


def _last_line(err: str) -> str:
    """The CLI's own line (progress bars of the stage may precede it on stderr)."""
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("gcl-pipeline:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# --- 5. resume keeps the work when only iterations grew ----------------------------------------------------------


def _history(path: Path) -> list[dict]:
    return json.loads((path / "history.json").read_text())


def test_train_resume_with_more_iterations_continues_the_killed_run(demos: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = _start("train", "--demos", str(demos), "--output", str(run), "--iterations", "5", *TRAIN)
    partial = _wait_for(proc, lambda: next((p for p in _partials(tmp_path) if (p / "ckpt-0003").is_dir()), None))
    _stop(proc, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL and not run.exists()
    done = _history(partial)
    assert len(done) >= 3

    other = _cli("train", "--demos", str(demos), "--output", str(run), "--iterations", "8", "--resume",
                 *TRAIN[:-4], "--ioc-steps", "61", "--seed", "3")
    assert other.returncode == 1
    line = _last_line(other.stderr)
    assert "cannot resume" in line and "train.ioc_steps" in line and "iterations" in line, line
    assert _partials(tmp_path) == [partial] and _history(partial) == done  # the work is kept

    resumed = _cli("train", "--demos", str(demos), "--output", str(run), "--iterations", "8", "--resume", *TRAIN)
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming" in resumed.stderr
    history = _history(run)
    assert len(history) == 8 + 1 and history[: len(done)] == done and history[-1]["controller"] == "final"
    assert json.loads((run / MANIFEST).read_text())["settings"]["iterations"] == 8
    assert not _partials(tmp_path)


def test_sigterm_during_run_keeps_train_partial_and_run_resume_continues_it(tmp_path: Path) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text(RUN_CONFIG.format(iterations=4, ioc_steps=60))
    out = tmp_path / "out"
    proc = _start("run", "--config", str(cfg), "--output", str(out))
    train_dir = out / "cache" / "train"
    partial = _wait_for(proc, lambda: next((p for p in _partials(train_dir) if (p / "ckpt-0002").is_dir()), None))
    _, err = _stop(proc, signal.SIGTERM)
    assert proc.returncode == 143
    assert "terminated" in _last_line(err)
    assert partial.is_dir() and not (out / "run.json").exists()
    done = _history(partial)

    stale = [out / "cache" / "ingest" / ".ffffffffffffffff.partial-ffffffffffffffff",
             out / "cache" / "train" / ".eeeeeeeeeeeeeeee.old-eeeeeeeeeeeeeeee"]
    for p in stale:  # what dead runs of other settings left: swept, unlike train's partial
        p.mkdir()
    cfg.write_text(RUN_CONFIG.format(iterations=6, ioc_steps=60))
    resumed = _cli("run", "--config", str(cfg), "--output", str(out), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming" in resumed.stderr
    record = json.loads((out / "run.json").read_text())
    assert record["ingest"]["cached"] and not record["train"]["cached"]
    history = _history(out / "train")
    assert len(history) == 6 + 1 and history[: len(done)] == done and history[-1]["controller"] == "final"
    assert not _partials(train_dir) and not any(p.exists() for p in stale)


# --- 4. two runs at once on one output ---------------------------------------------------------------------------

ROUNDS = 4  # the first builds (one process builds, the other waits and takes the cache); the rest are cached


def test_two_concurrent_runs_on_one_output_both_finish(tmp_path: Path) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text(RUN_CONFIG.format(iterations=1, ioc_steps=5))
    out = tmp_path / "out"
    for r in range(ROUNDS):
        procs = [_start("run", "--config", str(cfg), "--output", str(out)) for _ in range(2)]
        results = [p.communicate(timeout=300) for p in procs]
        for proc, (_, err) in zip(procs, results, strict=True):
            assert proc.returncode == 0, f"round {r}: {err[-2000:]}"
        record = json.loads((out / "run.json").read_text())
        assert set(record) == {"ingest", "train", "eval"}
        for name, entry in record.items():
            link = out / name
            assert link.is_symlink() and link.resolve() == Path(entry["path"]).resolve()
            assert json.loads((link / MANIFEST).read_text())["key"] == entry["key"]
        assert not [p for p in out.iterdir() if ".link" in p.name or p.name.endswith(".tmp")]
        assert not [p for p in (out / "cache").rglob(".*") if ".partial-" in p.name or ".old-" in p.name]


_LINKER = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from gcl.pipelines.cache import StageResult
    from gcl.pipelines.stages import _write_links

    root, tag, times = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    results = {name: StageResult(root / "cache" / name / tag, tag * 4, False, {})
               for name in ("ingest", "train", "eval")}
    for _ in range(times):
        _write_links(root, results)
    print("ok", flush=True)
    """
)


def test_the_final_link_step_of_many_runs_at_once_never_fails(tmp_path: Path) -> None:
    """The step that failed ~5% of the time, hammered: 4 processes x 100 writes of the links and run.json."""
    script = tmp_path / "linker.py"
    script.write_text(_LINKER)
    root = tmp_path / "out"
    tags = ["a" * 4, "b" * 4, "c" * 4, "d" * 4]
    for tag in tags:
        for name in ("ingest", "train", "eval"):
            (root / "cache" / name / tag).mkdir(parents=True)
    procs = [subprocess.Popen([sys.executable, str(script), str(root), tag, "100"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for tag in tags]
    for proc in procs:
        out, err = proc.communicate(timeout=240)
        assert proc.returncode == 0 and out.strip() == "ok", err[-2000:]
    record = json.loads((root / "run.json").read_text())
    tag = Path(record["ingest"]["path"]).name
    assert all(Path(entry["path"]).name == tag for entry in record.values())  # one run's record, whole
    assert all((root / name).resolve().name == tag for name in record)  # and the links that go with it
    assert sorted(p.name for p in root.iterdir()) == ["cache", "eval", "ingest", "run.json", "train"]


# --- 6. paths from metadata stay inside the dataset; repo ids are owner/name ------------------------------------


@pytest.fixture
def small_dataset(tmp_path: Path) -> Path:
    rng = np.random.default_rng(0)
    frames = np.zeros((4, 16, 16, 3), np.uint8)
    frames[:, 4:8, 4:8] = 255
    root = tmp_path / "ds"
    write_dataset(root, [Episode(rng.normal(size=(4, 2)), rng.normal(size=(4, 2)), {"front": frames})],
                  DatasetSpec(repo_id="local/ds", fps=10, task_text="t", state_names=["a", "b"], action_names=["u", "v"],
                              cameras=["front"]))
    return root


@pytest.mark.parametrize("field", ["video_path", "data_path"])
def test_a_metadata_path_leading_outside_the_dataset_is_refused(small_dataset: Path, tmp_path: Path,
                                                               field: str) -> None:
    info_path = small_dataset / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info[field] = "../../etc/passwd"
    info_path.write_text(json.dumps(info))
    with pytest.raises(UserError) as err:
        load_dataset(small_dataset).load_frames("front")
    assert "meta/info.json" in str(err.value) and field in str(err.value)
    out = _cli("ingest", str(small_dataset), "--format", "lerobot", "--output", str(tmp_path / "copy"))
    assert out.returncode == 1
    line = _last_line(out.stderr)
    assert "meta/info.json" in line and f"{field}: '../../etc/passwd'" in line and "inside the dataset" in line
    assert not (tmp_path / "copy").exists()


def test_repo_ids_are_owner_name_of_safe_characters(tmp_path: Path) -> None:
    from gcl.datasets.sources.lerobot_source import is_repo_id

    assert is_repo_id("lerobot/pusht") and is_repo_id("my-org/data_set.v2")
    for bad in ("a/../../etc", "../x", "owner/..", "own er/x", "x/y;rm", "a/b/c", "./x", "ownér/x", "a/b..c"):
        assert not is_repo_id(bad), bad
    (tmp_path / "owner").mkdir()
    for bad in ("owner/../../etc", "own er/name", "x/y;rm -rf", "ownér/x"):
        out = _cli("ingest", bad, "--format", "lerobot", "--output", str(tmp_path / "o"), cwd=tmp_path)
        assert out.returncode == 1, bad
        assert "not a repo id (owner/name of letters, digits" in _last_line(out.stderr), out.stderr
    out = _cli("ingest", "owner/name", "--format", "lerobot", "--output", str(tmp_path / "o"), cwd=tmp_path)
    assert out.returncode == 1 and "not found in the local hub cache" in _last_line(out.stderr)
    assert not (tmp_path / "o").exists()
