"""The cache never serves a wrong artifact: the manifest records every file (size, time, sha256), a
hit checks it, and an input edited in place is a new key for what is built from it."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from gcl.pipelines import stages
from gcl.pipelines.cache import artifact_changed, content_hash, read_manifest
from gcl.pipelines.config import stage_settings

TRAIN = {"task": "nav2d", "iterations": 1, "ioc_steps": 2, "conditions": [0], "gps": {"conditions": 0}}


@pytest.fixture()
def built(tmp_path) -> tuple[Path, Path]:
    demos = stages.ingest(stage_settings("ingest", {"generate": "nav2d", "episodes": 1}), tmp_path / "demos").path
    run = stages.train(stages.train_settings(TRAIN, demos), demos, tmp_path / "run").path
    return demos, run


def test_the_manifest_records_every_file(built) -> None:
    demos, run = built
    for artifact in (demos, run):
        files = read_manifest(artifact)["files"]
        on_disk = {p.relative_to(artifact).as_posix() for p in artifact.rglob("*") if p.is_file()} - {"manifest.json"}
        assert set(files) == on_disk and all(len(f["sha256"]) == 64 for f in files.values())
        assert artifact_changed(artifact, read_manifest(artifact)) is None


@pytest.mark.parametrize("damage", ["delete", "zeros", "extra"])
def test_a_damaged_cached_artifact_is_rebuilt_with_one_line(built, damage, capsys) -> None:
    demos, run = built
    weights = run / "controllers.safetensors"
    original = weights.read_bytes()
    if damage == "delete":
        weights.unlink()
    elif damage == "zeros":
        weights.write_bytes(bytes(len(original)))  # same size, valid-looking, wrong
    else:
        (run / "stray.txt").write_text("not built by the stage")
    capsys.readouterr()
    result = stages.train(stages.train_settings(TRAIN, demos), demos, run)
    err = capsys.readouterr().err
    assert not result.cached and "changed: train" in err and "rebuilding" in err
    assert weights.read_bytes() == original  # the same inputs and seed rebuild the same bytes
    assert not (run / "stray.txt").exists()
    assert stages.train(stages.train_settings(TRAIN, demos), demos, run).cached


def test_a_touched_file_with_the_same_bytes_is_still_a_hit(built) -> None:
    demos, run = built
    weights = run / "controllers.safetensors"
    os.utime(weights, ns=(weights.stat().st_atime_ns, weights.stat().st_mtime_ns + 10**9))
    assert stages.train(stages.train_settings(TRAIN, demos), demos, run).cached


def test_a_dataset_edited_in_place_is_a_new_key_downstream(built, tmp_path) -> None:
    demos, run = built
    before = content_hash(demos)
    parquet = next((demos / "data").rglob("*.parquet"))
    parquet.write_bytes(parquet.read_bytes())  # rewritten in place: same bytes, so the same identity
    assert content_hash(demos) == before
    import pyarrow.parquet as pq

    table = pq.read_table(parquet)
    pq.write_table(table.slice(0, table.num_rows), parquet, compression="gzip")  # other bytes, same rows
    assert content_hash(demos).startswith("sha256:") and content_hash(demos) != before
    rebuilt = stages.train(stages.train_settings(TRAIN, demos), demos, tmp_path / "run2")
    assert not rebuilt.cached and rebuilt.key != json.loads((run / "manifest.json").read_text())["key"]
