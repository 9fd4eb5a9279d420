"""The global policy through the pipeline: saved in the run, loaded as act(t, x, frame), scored by eval
on random conditions as variant ``global``, with its sample count."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcl import config
from gcl.envs import get_task
from gcl.errors import UserError
from gcl.files import read_arrays
from gcl.pipelines.config import EvalSettings, stage_settings
from gcl.pipelines.evaluate import evaluate
from gcl.pipelines.generate import generate_demos
from gcl.pipelines.run_dir import load_robot_policy
from gcl.splits import Split
from gcl.pipelines.trainer import train

RAW = {"task": "nav2d", "conditions": [0, 1], "iterations": 3, "samples_per_iter": 4, "ioc_steps": 30, "seed": 1,
       "gps": {"steps": 60, "conditions": 0, "hidden": [64, 64]}}


@pytest.fixture(scope="module")
def gps_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("gps")
    generate_demos("nav2d", 4, root / "demos", seed=0)
    train(stage_settings("train", RAW), root / "demos", None, root / "run")
    return root / "run"


def _record(report: dict, variant: str) -> dict:
    (rec,) = [r for r in report["records"] if r["variant"] == variant]
    return rec


def test_the_run_holds_the_global_policy_and_it_acts_on_any_condition(gps_run: Path) -> None:
    meta = json.loads((gps_run / "global_policy.json").read_text())
    assert meta["dZ"] == 4 and meta["dU"] == 2 and meta["updates"] == 4  # catch-up S-step + one per iteration
    assert meta["state_names"] == ["px", "py", "vx", "vy"] and meta["vision"] is False
    history = json.loads((gps_run / "history.json").read_text())
    assert all(np.isfinite(h["global_loss"]) for h in history if h["controller"] != "final")
    policy = load_robot_policy(gps_run)
    task = get_task("nav2d")
    for cond in task.random_conditions(3, seed=0):
        x0 = task.initial_state(cond)
        u = policy.act(0, x0)
        assert u.shape == (2,) and np.all(np.isfinite(u))
        assert np.all(u <= task.action_high) and np.all(u >= task.action_low)
    assert not np.array_equal(policy.act(0, np.zeros(4)), policy.act(0, np.array([-1.0, 0.5, 0, 0])))


def test_eval_on_random_conditions_scores_the_global_policy_deterministically(gps_run: Path, tmp_path: Path) -> None:
    settings = EvalSettings(conditions="random", count=3, rollouts=2, seed=4)
    evaluate(settings, gps_run, tmp_path / "a", workers=1)
    evaluate(settings, gps_run, tmp_path / "b", workers=2)
    a = json.loads((tmp_path / "a" / "report.json").read_text())
    b = json.loads((tmp_path / "b" / "report.json").read_text())
    assert a["records"] == b["records"]
    variants = [r["variant"] for r in a["records"]]
    assert variants == ["initial", "controller", "global"]
    glob, pol = _record(a, "global"), _record(a, "controller")
    run = json.loads((gps_run / "run.json").read_text())
    assert glob["samples"] == pol["samples"] == run["samples_used"] == 12  # no samples of its own
    assert [r["rollouts"] for r in glob["per_condition"]] == [1, 1, 1]  # its mean, on a deterministic reset
    drawn = [c.to_json()["params"] for c in get_task("nav2d").random_conditions(3, seed=4)]
    assert [r["params"] for r in glob["per_condition"]] == drawn
    assert all(r["source_condition"] in (0, 1) for r in pol["per_condition"])
    evaluate(EvalSettings(conditions="random", count=3, rollouts=2, seed=5), gps_run, tmp_path / "c", workers=1)
    c = json.loads((tmp_path / "c" / "report.json").read_text())
    assert [r["params"] for r in _record(c, "global")["per_condition"]] != drawn


def test_eval_of_several_splits_reports_each_as_it_is_alone(gps_run: Path, tmp_path: Path) -> None:
    both = EvalSettings(conditions="train,random", count=3, rollouts=2, seed=4)
    summary = evaluate(both, gps_run, tmp_path / "both", workers=2)
    report = json.loads((tmp_path / "both" / "report.json").read_text())
    assert report["split"] == "train,random"
    assert [(r["split"], r["variant"]) for r in report["records"]] == [
        (s, v) for s in ("train", "random") for v in ("initial", "controller", "global")]
    assert set(summary["success_rate"]) == {f"{s}/{v}" for s in ("train", "random") for v in ("initial", "controller", "global")}
    for split in ("train", "random"):
        evaluate(EvalSettings(conditions=split, count=3, rollouts=2, seed=4), gps_run, tmp_path / split, workers=1)
        alone = json.loads((tmp_path / split / "report.json").read_text())["records"]
        assert [r for r in report["records"] if r["split"] == split] == alone
    assert stage_settings("eval", {"conditions": ["train", "random"]}).conditions == (Split.TRAIN, Split.RANDOM)
    with pytest.raises(UserError, match="eval.conditions: 'random,random' names a split twice"):
        stage_settings("eval", {"conditions": "random,random"})
    with pytest.raises(UserError, match="eval.conditions: 'tset' is not one of"):
        stage_settings("eval", {"conditions": "train,tset"})


def test_a_run_without_the_global_policy_has_no_global_variant(tmp_path: Path, gps_run: Path) -> None:
    demos = gps_run.parent / "demos"
    work = tmp_path / "lg"
    train(stage_settings("train", config.merge(RAW, {"global_policy": False, "iterations": 1})), demos, None, work)
    assert not (work / "global_policy.json").exists()
    evaluate(EvalSettings(conditions="val", count=4, rollouts=1), work, tmp_path / "ev", workers=1)
    report = json.loads((tmp_path / "ev" / "report.json").read_text())
    assert [r["variant"] for r in report["records"]] == ["initial", "controller"]
    assert [r["condition"] for r in report["records"][0]["per_condition"]] == [0, 1, 2, 3]
    with pytest.raises(UserError, match="global_policy.json: not found"):
        load_robot_policy(work)


def test_behaviour_cloning_trains_the_same_network_on_the_demos_and_eval_scores_it(gps_run: Path,
                                                                                   tmp_path: Path) -> None:
    demos = gps_run.parent / "demos"
    work = tmp_path / "bc"
    summary = train(stage_settings("train", config.merge(RAW, {"ioc": {"method": "bc"}})), demos, None, work)
    assert summary["method"] == "bc" and summary["samples_used"] == 0
    meta = json.loads((work / "run.json").read_text())
    assert meta["method"] == "bc" and meta["conditions"] == [0, 1, 2, 3] and meta["samples_used"] == 0
    history = json.loads((work / "history.json").read_text())
    assert len(history) == 3 and history[-1]["bc_loss"] < history[0]["bc_loss"]
    assert json.loads((work / "global_policy.json").read_text())["settings"]["hidden"] == [64, 64]
    evaluate(EvalSettings(conditions="random", count=2, seed=4), work, tmp_path / "ev", workers=1)
    report = json.loads((tmp_path / "ev" / "report.json").read_text())
    (rec,) = report["records"]
    assert rec["variant"] == "global" and rec["method"] == "bc" and rec["samples"] == 0
    assert [r["source_condition"] for r in rec["per_condition"]] == [None, None]


def test_guide_conditions_join_the_c_and_s_steps_but_never_the_ioc(gps_run: Path, tmp_path: Path) -> None:
    """gps.conditions: draws of the training stream past the demo conditions, with controllers of their
    own fitted by MDGPS under the shared cost; the run returns, scores and saves the demo conditions'."""
    demos = gps_run.parent / "demos"
    work = tmp_path / "guided"
    raw = config.merge(RAW, {"iterations": 2, "gps": {"conditions": 2}})
    summary = train(stage_settings("train", raw), demos, None, work)
    task = get_task("nav2d")
    fixed = task.fixed_conditions("train")
    meta = json.loads((work / "run.json").read_text())
    assert summary["conditions"] == meta["conditions"] == [0, 1]
    assert meta["guide_conditions"] == [len(fixed), len(fixed) + 1]  # past the fixed ones, which demos may use
    starts = {tuple(task.condition("train", c).params["start"]) for c in meta["guide_conditions"]}
    assert not starts & {tuple(c.params["start"]) for c in fixed}
    history = json.loads((work / "history.json").read_text())
    for record in history[:-1]:
        assert [c["condition"] for c in record["conditions"]] == [0, 1]
        guides = record["guide_conditions"]
        assert [g["condition"] for g in guides] == meta["guide_conditions"]
        assert all(np.isfinite(g["kl"]) and "ioc_loss" not in g for g in guides)
    assert history[-1]["controller"] == "final" and "guide_conditions" not in history[-1]
    assert [c["condition"] for c in history[-1]["conditions"]] == [0, 1]
    saved = read_arrays(work / "controllers.safetensors")
    assert {k.split("/")[1] for k in saved} == {"0", "1"}
    plain = tmp_path / "plain"
    train(stage_settings("train", config.merge(raw, {"gps": {"conditions": 0}})), demos, None, plain)
    # the demo conditions' first samples are the same, and so is the cost's first update: the guides'
    # samples never reach the IOC
    assert json.loads((plain / "history.json").read_text())[0]["ioc_loss"] == history[0]["ioc_loss"]
    x = np.array([-1.0, 0.7, 0.0, 0.0])
    assert not np.array_equal(load_robot_policy(plain).act(0, x), load_robot_policy(work).act(0, x))


def test_guide_conditions_need_the_global_policy_and_the_train_split(gps_run: Path) -> None:
    from gcl.pipelines.demos import load_demos
    from gcl.algorithms.gcl_loop import guide_conditions

    task = get_task("nav2d")
    demos = load_demos(gps_run.parent / "demos", task, None, None)
    guided = config.merge(RAW, {"gps": {"conditions": 3}})
    assert [c.index for c in guide_conditions(task, stage_settings("train", guided), demos)] == [4, 5, 6]
    # a condition named past the fixed ones moves the guides past it
    named = stage_settings("train", config.merge(guided, {"conditions": [0, 6], "init": {"source": "random"}}))
    assert [c.index for c in guide_conditions(task, named, demos)] == [7, 8, 9]
    for other in ({"global_policy": False}, {"split": "test"}):
        assert guide_conditions(task, stage_settings("train", config.merge(guided, other)), demos) == []
