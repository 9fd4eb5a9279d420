"""--generate: expert demos from gcl.envs written through the same writer, deterministic per seed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcl.datasets import IngestSettings, ingest, load_dataset
from gcl.errors import UserError
from gcl.files import staged_directory
from gcl.pipelines.generate import generate_demos, open_generate


def test_generate_nav2d(tmp_path):
    from gcl.envs import get_task, rollout

    summary = generate_demos("nav2d", 3, tmp_path / "a", seed=4)
    assert summary["episodes"] == 3 and summary["format"] == "generate"
    ds = load_dataset(tmp_path / "a")
    task = get_task("nav2d")
    assert ds.state_names == list(task.state_names) and ds.fps == task.fps
    meta = json.loads((tmp_path / "a/meta/gcl_source.json").read_text())
    conds = task.conditions("train")
    assert [e["condition"] for e in meta["episodes"]] == [i % len(conds) for i in range(3)]
    assert 0 < meta["success_rate"] <= 1
    # episode 1 is the expert's rollout on train condition 1 with rng (seed, 1, attempt)
    ep = meta["episodes"][1]
    rng = np.random.default_rng([4, 1, ep["attempt"]])
    want = rollout(task, conds[1], task.expert(conds[1], rng), rng=rng)
    np.testing.assert_array_equal(ds.episodes[1].states, want.X.astype(np.float32))
    np.testing.assert_array_equal(ds.episodes[1].actions, want.U.astype(np.float32))
    assert all(task.success(e.states[None], conds[i % len(conds)])[0] for i, e in enumerate(ds.episodes))
    generate_demos("nav2d", 3, tmp_path / "b", seed=4)
    again = load_dataset(tmp_path / "b")
    for x, y in zip(ds.episodes, again.episodes, strict=True):
        np.testing.assert_array_equal(x.actions, y.actions)


def test_generate_unknown_task(tmp_path):
    with pytest.raises(UserError, match="task: 'nope' is not one of"):
        generate_demos("nope", 1, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def _failing_source(options: IngestSettings):
    """The generated demos of ``options``, failing after the first episode was yielded."""
    source = open_generate(options)
    first = next(source.episodes)

    def failing():
        yield first
        raise UserError("demo source: broken")

    source.episodes = failing()
    return source


@pytest.mark.parametrize("door", ["stage", "staged_directory"])
def test_a_source_failing_midway_leaves_nothing(tmp_path, monkeypatch, door):
    """Episodes that fail after the first was written: no output and no staging folder remain, whether
    the ingest stage builds the dataset (in the stage cache's partial folder) or a direct caller
    stages it."""
    if door == "stage":
        import gcl.pipelines.generate
        from gcl.pipelines import stages

        monkeypatch.setattr(gcl.pipelines.generate, "open_generate", _failing_source)
        with pytest.raises(UserError, match="broken"):
            stages.ingest(IngestSettings(generate="nav2d", episodes=2), tmp_path / "x")
        assert [p.name for p in tmp_path.iterdir()] == []  # no artifact, no lock file
    else:
        options = IngestSettings(generate="nav2d", episodes=2)
        with pytest.raises(UserError, match="broken"), staged_directory(tmp_path / "x") as target:
            ingest(_failing_source(options), target, options)
        assert list(tmp_path.iterdir()) == []


def test_datasets_ingest_does_not_generate(tmp_path):
    with pytest.raises(UserError, match="gcl.pipelines.generate.open_generate"):
        ingest(None, tmp_path / "x", IngestSettings(generate="nav2d", episodes=1))
    assert not (tmp_path / "x").exists()
