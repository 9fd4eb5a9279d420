"""Checkpoints of the GCL loop: exact round trip, only complete ones are ever loaded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcl.errors import UserError
from gcl.files import read_arrays, write_arrays
from gcl.arrays import prefixed, unprefixed
from gcl.pipelines.checkpoint import load_latest_checkpoint, remove_checkpoints, save_checkpoint


def test_round_trip_keeps_only_the_newest(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    a1 = {"x": rng.normal(size=(3, 2)), "step": np.array(5, dtype=np.int64)}
    a2 = {"x": rng.normal(size=(3, 2)), "step": np.array(6, dtype=np.int64)}
    save_checkpoint(tmp_path, 1, a1, {"iteration": 1, "big": 2**100})
    save_checkpoint(tmp_path, 2, a2, {"iteration": 2})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt-0002"]
    iteration, arrays, state = load_latest_checkpoint(tmp_path)
    assert iteration == 2 and state == {"iteration": 2}
    assert np.array_equal(arrays["x"], a2["x"]) and arrays["x"].dtype == np.float64
    remove_checkpoints(tmp_path)
    assert load_latest_checkpoint(tmp_path) is None


def test_a_torn_checkpoint_is_ignored(tmp_path: Path) -> None:
    save_checkpoint(tmp_path, 1, {"x": np.ones(2)}, {"iteration": 1})
    torn = tmp_path / ".ckpt-0002.tmp"  # what a kill during the write of checkpoint 2 leaves
    torn.mkdir()
    (torn / "arrays.safetensors").write_bytes(b"\x00\x01")
    iteration, arrays, _ = load_latest_checkpoint(tmp_path)
    assert iteration == 1 and np.array_equal(arrays["x"], np.ones(2))
    save_checkpoint(tmp_path, 2, {"x": np.zeros(2)}, {"iteration": 2})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt-0002"]


def test_prefixes_and_bad_files(tmp_path: Path) -> None:
    arrays = prefixed("policy0", prefixed("controller", {"K": np.eye(2)}))
    assert list(arrays) == ["policy0/controller/K"]
    assert list(unprefixed("controller", unprefixed("policy0", arrays))) == ["K"]
    write_arrays(tmp_path / "w.safetensors", {"a": np.arange(3.0)})
    assert np.array_equal(read_arrays(tmp_path / "w.safetensors")["a"], np.arange(3.0))
    (tmp_path / "bad.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(UserError, match="bad.safetensors: unreadable safetensors"):
        read_arrays(tmp_path / "bad.safetensors")
