"""The stage cache: hits, misses, --force, crash safety, concurrency."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from gcl.errors import UserError
from gcl.pipelines.cache import MANIFEST, StageSpec, content_hash, read_manifest, run_stage


class Builder:
    """A stage body that writes its settings and counts how often it ran."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, work: Path) -> dict:
        self.calls += 1
        work.mkdir()
        (work / "out.txt").write_text(f"build {self.calls}")
        return {"calls": self.calls}


def test_hit_after_build(tmp_path: Path) -> None:
    spec = StageSpec("demo", {"a": 1})
    build = Builder()
    first = run_stage(spec, tmp_path / "art", build)
    second = run_stage(spec, tmp_path / "art", build)
    assert (first.cached, second.cached) == (False, True)
    assert build.calls == 1
    manifest = read_manifest(tmp_path / "art")
    assert manifest["key"] == spec.key() and manifest["settings"] == {"a": 1}
    assert set(manifest) >= {"key", "settings", "inputs", "versions", "timings", "created", "summary"}


def test_changed_setting_or_input_byte_is_a_miss(tmp_path: Path) -> None:
    data = tmp_path / "input.bin"
    data.write_bytes(b"\x00\x01\x02")
    base = StageSpec("demo", {"a": 1}, {"input": data})
    key = base.key()
    assert StageSpec("demo", {"a": 2}, {"input": data}).key() != key
    assert StageSpec("other", {"a": 1}, {"input": data}).key() != key
    data.write_bytes(b"\x00\x01\x03")
    assert base.key() != key
    # A changed input under an existing target is refused, not silently reused.
    run_stage(StageSpec("demo", {"a": 1}), tmp_path / "art", Builder())
    with pytest.raises(UserError, match="--force"):
        run_stage(StageSpec("demo", {"a": 2}), tmp_path / "art", Builder())


def test_folder_inputs_hash_content_and_artifacts_hash_their_key(tmp_path: Path) -> None:
    folder = tmp_path / "folder"
    (folder / "sub").mkdir(parents=True)
    (folder / "sub" / "x.txt").write_text("one")
    h1 = content_hash(folder)
    (folder / "sub" / "x.txt").write_text("two")
    assert content_hash(folder) != h1
    result = run_stage(StageSpec("demo", {}), tmp_path / "art", Builder())
    assert content_hash(result.path) == "artifact:" + result.key


def test_force_rebuilds_and_replaces(tmp_path: Path) -> None:
    spec = StageSpec("demo", {"a": 1})
    build = Builder()
    run_stage(spec, tmp_path / "art", build)
    again = run_stage(spec, tmp_path / "art", build, force=True)
    assert not again.cached and build.calls == 2
    assert (tmp_path / "art" / "out.txt").read_text() == "build 2"
    assert not list(tmp_path.glob(".art.*-*"))


@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt()])
def test_stage_raising_midway_leaves_nothing_and_next_run_recomputes(tmp_path: Path, error: BaseException) -> None:
    def failing(work: Path) -> dict:
        work.mkdir()
        (work / "half.txt").write_text("half")
        raise error

    spec = StageSpec("demo", {"a": 1})
    with pytest.raises(type(error)):
        run_stage(spec, tmp_path / "art", failing)
    assert not (tmp_path / "art").exists()
    assert not list(tmp_path.glob(".art.partial-*"))
    build = Builder()
    assert not run_stage(spec, tmp_path / "art", build).cached and build.calls == 1


def test_failed_force_keeps_the_old_artifact(tmp_path: Path) -> None:
    spec = StageSpec("demo", {"a": 1})
    run_stage(spec, tmp_path / "art", Builder())

    def failing(work: Path) -> dict:
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        run_stage(spec, tmp_path / "art", failing, force=True)
    assert (tmp_path / "art" / "out.txt").read_text() == "build 1"
    assert read_manifest(tmp_path / "art")["key"] == spec.key()


def test_resumable_stage_keeps_partial_until_resumed(tmp_path: Path) -> None:
    spec = StageSpec("train", {"a": 1})

    def first(work: Path) -> dict:
        work.mkdir()
        (work / "checkpoint").write_text("iteration 3")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_stage(spec, tmp_path / "run", first, resumable=True)
    assert not (tmp_path / "run").exists()

    def resumed(work: Path) -> dict:
        return {"from": (work / "checkpoint").read_text()}

    result = run_stage(spec, tmp_path / "run", resumed, resume=True, resumable=True)
    assert result.manifest["summary"] == {"from": "iteration 3"}


_CONCURRENT = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from gcl.pipelines.cache import StageSpec, run_stage

    target, log = Path(sys.argv[1]), Path(sys.argv[2])

    def build(work):
        with open(log, "a") as fh:
            fh.write("build\\n")
        work.mkdir()
        for i in range(20):
            (work / f"part{i}.txt").write_text(str(i))
            time.sleep(0.02)
        return {}

    r = run_stage(StageSpec("demo", {"a": 1}), target, build, log=lambda m: None)
    print("cached" if r.cached else "built")
    """
)


def test_two_concurrent_runs_give_one_intact_artifact(tmp_path: Path) -> None:
    script = tmp_path / "run.py"
    script.write_text(_CONCURRENT)
    target, log = tmp_path / "art", tmp_path / "log.txt"
    procs = [subprocess.Popen([sys.executable, str(script), str(target), str(log)], stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = sorted(p.communicate(timeout=120)[0].strip() for p in procs)
    assert all(p.returncode == 0 for p in procs)
    assert outs == ["built", "cached"]
    assert log.read_text().count("build") == 1
    assert sorted(f.name for f in target.iterdir()) == sorted([MANIFEST] + [f"part{i}.txt" for i in range(20)])
    assert json.loads((target / MANIFEST).read_text())["stage"] == "demo"


def test_key_covers_the_package_code(monkeypatch: pytest.MonkeyPatch) -> None:
    from gcl.pipelines import cache

    spec = StageSpec("demo", {"a": 1})
    key = spec.key()
    monkeypatch.setattr(cache, "code_fingerprint", lambda: "0" * 64)
    assert spec.key() != key


def test_fingerprint_leaves_out_the_settings_data_but_not_the_code(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    import gcl
    from gcl.pipelines import cache

    pkg = tmp_path / "gcl"
    (pkg / "configs" / "tasks").mkdir(parents=True)
    (pkg / "envs").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "configs" / "tasks" / "t.toml").write_text("[train]\niterations = 1\n")
    (pkg / "envs" / "m.xml").write_text("<mujoco/>")

    def fingerprint() -> str:
        cache.code_fingerprint.cache_clear()
        return cache.code_fingerprint()

    monkeypatch.setattr(gcl, "__file__", str(pkg / "__init__.py"))
    try:
        base = fingerprint()
        (pkg / "configs" / "tasks" / "t.toml").write_text("[train]\niterations = 2\n")
        assert fingerprint() == base
        (pkg / "envs" / "m.xml").write_text("<mujoco model='moved'/>")
        moved = fingerprint()
        assert moved != base
        (pkg / "__init__.py").write_text("X = 1\n")
        assert fingerprint() != moved
    finally:
        monkeypatch.undo()
        cache.code_fingerprint.cache_clear()


def test_a_task_files_learner_default_reaches_the_train_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the task files are out of the code fingerprint, so the merged settings must carry them
    from gcl.pipelines import config as pipeline_config
    from gcl.pipelines import stages

    demos = tmp_path / "demos"
    demos.mkdir()
    (demos / "data.txt").write_text("x")
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    monkeypatch.setattr(pipeline_config, "TASK_DEFAULTS_DIR", tasks)
    (tasks / "nav2d.toml").write_text("[train.ioc]\nw_u = 0.05\n")
    key = stages.plan_train(stages.train_settings({"task": "nav2d"}, demos), demos).spec.key()
    (tasks / "nav2d.toml").write_text("[train.ioc]\nw_u = 0.07\n")
    changed = stages.plan_train(stages.train_settings({"task": "nav2d"}, demos), demos).spec
    assert changed.settings["ioc"]["w_u"] == 0.07
    assert changed.key() != key
