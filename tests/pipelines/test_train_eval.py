"""train (Algorithm 1) → eval on small real runs: improvement, resume bit for bit, determinism, bad input."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from gcl import config
from gcl.datasets import DatasetSpec, Episode, write_dataset
from gcl.errors import UserError
from gcl.files import read_arrays
from gcl.algorithms import gcl_loop
from gcl.pipelines import run_dir
from gcl.pipelines.checkpoint import load_latest_checkpoint
from gcl.algorithms.settings import TrainSettings
from gcl.pipelines.config import EvalSettings, stage_settings, task_defaults
from gcl.pipelines.evaluate import evaluate
from gcl.pipelines.generate import generate_demos
from gcl.pipelines.trainer import train

# one training condition of nav2d, 5 samples per iteration (paper §6.1), a short run, and a small
# global policy (nav2d's own, with 32 guide conditions, is sized for results, not tests)
SMALL_RAW = {"task": "nav2d", "conditions": [0], "init": {"source": "random"}, "iterations": 4,
             "samples_per_iter": 5, "ioc_steps": 100, "seed": 3, "gps": {"conditions": 0, "hidden": [64, 64], "steps": 100}}


def small(**over) -> TrainSettings:
    """SMALL with ``over`` laid on top (nested dicts for tables), as ``gcl-pipeline train`` builds it:
    with nav2d's learner defaults from gcl/configs/tasks/nav2d.toml."""
    return stage_settings("train", config.merge(SMALL_RAW, over))


SMALL = small()


@pytest.fixture(scope="module")
def nav_demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four expert demonstrations of nav2d (one per training condition), written by ingest --generate."""
    root = tmp_path_factory.mktemp("demos") / "nav2d"
    generate_demos("nav2d", 4, root, seed=0)
    return root


@pytest.fixture(scope="module")
def baseline_run(nav_demos: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted SMALL run."""
    work = tmp_path_factory.mktemp("runs") / "baseline"
    train(SMALL, nav_demos, None, work)
    return work


def _run_arrays(run: Path) -> dict[str, np.ndarray]:
    arrays = {f"controllers/{k}": v for k, v in read_arrays(run / run_dir.CONTROLLERS).items()}
    for path in sorted((run / run_dir.COSTS_DIR).glob("*.safetensors")):
        arrays |= {f"{path.stem}/{k}": v for k, v in read_arrays(path).items()}
    policy = run / "global_policy.safetensors"
    if policy.is_file():
        arrays |= {f"global_policy/{k}": v for k, v in read_arrays(policy).items()}
    return arrays


def _assert_same_run(a: Path, b: Path) -> None:
    xa, xb = _run_arrays(a), _run_arrays(b)
    assert sorted(xa) == sorted(xb)
    for key in xa:
        assert np.array_equal(xa[key], xb[key]), key
    assert json.loads((a / run_dir.HISTORY_JSON).read_text()) == json.loads((b / run_dir.HISTORY_JSON).read_text())


def _record(report: dict, variant: str) -> dict:
    (rec,) = [r for r in report["records"] if r["variant"] == variant]
    return rec


def test_train_eval_improves_on_the_initial_controller(baseline_run: Path, tmp_path: Path) -> None:
    run = baseline_run
    for name in ("run.json", "history.json", "controllers.safetensors", "costs/0.safetensors", "costs/0.json"):
        assert (run / name).is_file(), name
    assert not [p for p in run.iterdir() if p.name.startswith(("ckpt-", ".ckpt-"))]
    history = json.loads((run / "history.json").read_text())
    assert [h["samples"] for h in history] == [5, 10, 15, 20, 20]
    # each iteration scores the controller it started from; the last record is the returned one
    assert [h["controller"] for h in history] == ["q_0", "q_1", "q_2", "q_3", "final"]
    assert [h["controller_samples"] for h in history] == [0, 5, 10, 15, 20]
    meta = json.loads((run / "run.json").read_text())
    assert meta["task"] == "nav2d" and meta["conditions"] == [0] and meta["samples_used"] == 20
    # the resolved settings, nested as the TOML tables (the method lives in [train.ioc] only)
    assert meta["settings"] == config.to_dict(SMALL) and "method" not in meta
    assert meta["settings"]["ioc"]["method"] == "gcl" and meta["settings"]["init"]["source"] == "random"
    assert run_dir.load_run(run).settings == SMALL

    out = tmp_path / "eval"
    summary = evaluate(EvalSettings(rollouts=5, reoptimize=True, reopt_iterations=4), run, out)
    report = json.loads((out / "report.json").read_text())
    assert summary["report"] == "report.json" and len(summary["lines"]) == 4
    initial, policy, reopt, glob = (_record(report, v) for v in ("initial", "controller", "reopt", "global"))
    assert glob["samples"] == 20 and glob["optimisation_samples"] == 0
    # the learned controller beats q_0 on the ground-truth cost it never saw
    assert policy["true_cost"] < initial["true_cost"]
    assert policy["final_distance"] < initial["final_distance"]
    assert policy["samples"] == 20 and initial["samples"] == 0
    assert reopt["per_condition"][0]["optimisation_samples"] == 20
    assert np.isfinite(reopt["true_cost"])
    for name in report["curves"].values():
        png = (out / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert report["videos"] == {}


def test_eval_on_test_conditions_uses_the_nearest_trained_controller(baseline_run: Path, tmp_path: Path) -> None:
    report_a = evaluate(EvalSettings(conditions="test", rollouts=2), baseline_run, tmp_path / "a", workers=2)
    report = json.loads((tmp_path / "a" / report_a["report"]).read_text())
    policy = _record(report, "controller")
    assert [p["condition"] for p in policy["per_condition"]] == [0, 1, 2, 3]
    assert {p["source_condition"] for p in policy["per_condition"]} == {0}
    # same seed, same report, whether the 4 conditions are scored in 2 worker processes or in this one
    evaluate(EvalSettings(conditions="test", rollouts=2), baseline_run, tmp_path / "b", workers=1)
    again = json.loads((tmp_path / "b" / "report.json").read_text())
    assert again["records"] == report["records"]


def test_train_is_deterministic(nav_demos: Path, baseline_run: Path, tmp_path: Path) -> None:
    train(SMALL, nav_demos, None, tmp_path / "same")
    _assert_same_run(baseline_run, tmp_path / "same")
    other = dataclasses.replace(SMALL, seed=SMALL.seed + 1, iterations=1)
    train(other, nav_demos, None, tmp_path / "other")
    first = json.loads((baseline_run / "history.json").read_text())[0]
    assert json.loads((tmp_path / "other" / "history.json").read_text())[0]["true_cost"] != first["true_cost"]


class _Killed(RuntimeError):
    """Stands in for a kill right after the sampling of an iteration."""


def _interrupting_sampler(monkeypatch: pytest.MonkeyPatch, after_calls: int) -> None:
    real = gcl_loop.sample_batch
    calls = {"n": 0}

    def sample_then_die(*args, **kwargs):
        samples = real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] == after_calls:
            raise _Killed(f"killed after sampling call {after_calls}")
        return samples

    monkeypatch.setattr(gcl_loop, "sample_batch", sample_then_die)


@pytest.mark.parametrize("method, conditions, guides, calls_per_iteration",
                         [("gcl", [0, 1], 0, 1), ("relent", [0], 0, 1), ("gcl", [0], 2, 1)])
def test_resume_after_a_kill_mid_iteration_is_bit_identical(
        nav_demos: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, method: str, conditions: list[int],
        guides: int, calls_per_iteration: int) -> None:
    """Two conditions share one cost (a log Z per condition); relent samples its fixed q_0 too; guide
    conditions (gps.conditions) come back with their controllers."""
    settings = small(ioc={"method": method}, conditions=conditions, iterations=3, gps={"conditions": guides})
    reference = tmp_path / "reference"
    train(settings, nav_demos, None, reference)
    work = tmp_path / "interrupted"
    with monkeypatch.context() as m:
        _interrupting_sampler(m, after_calls=2 * calls_per_iteration + 1)  # inside iteration 3
        with pytest.raises(_Killed):
            train(settings, nav_demos, None, work)
    assert not (work / "run.json").exists()
    iteration, _, state = load_latest_checkpoint(work)
    assert iteration == 2 and len(state["history"]) == 2
    assert not [p for p in work.iterdir() if p.name.endswith(".tmp")]
    summary = train(settings, nav_demos, None, work, resume=True)
    assert summary["iterations"] == 3
    assert (work / "global_policy.safetensors").is_file()  # the global policy is on by default
    _assert_same_run(reference, work)


def test_resume_with_other_settings_is_refused(nav_demos: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    work = tmp_path / "run"
    with monkeypatch.context() as m:
        _interrupting_sampler(m, after_calls=2)
        with pytest.raises(_Killed):
            train(SMALL, nav_demos, None, work)
    with pytest.raises(UserError, match="checkpoint: settings") as err:
        train(small(traj_opt={"kl_step": 2.0}), nav_demos, None, work, resume=True)
    assert "\n" not in str(err.value)


def test_unknown_task_is_one_line_error() -> None:
    # refused when the settings are built, before train could touch a run folder
    with pytest.raises(UserError, match="train.task: 'nav3d'") as err:
        small(task="nav3d")
    assert "\n" not in str(err.value)
    with pytest.raises(UserError, match="task: 'nav3d'"):
        dataclasses.replace(SMALL, task="nav3d")


def test_the_learned_cost_uses_the_task_torque_weight_unless_wu_is_given(baseline_run: Path, nav_demos: Path,
                                                                       tmp_path: Path) -> None:
    spec = json.loads((baseline_run / "costs" / "0.json").read_text())
    # w_u of nav2d comes from gcl/configs/tasks/nav2d.toml, not from the field default
    assert task_defaults("nav2d")["ioc"]["w_u"] == 0.05 and TrainSettings().ioc.w_u == 0.01
    assert SMALL.ioc.w_u == spec["w_u"] == 0.05
    train(small(iterations=1, ioc={"w_u": 0.2}), nav_demos, None, tmp_path / "wu")
    assert json.loads((tmp_path / "wu" / "costs" / "0.json").read_text())["w_u"] == 0.2


@pytest.mark.parametrize("over, words", [({"ioc": {"method": "maxent-irl"}}, "train.ioc.method: 'maxent-irl'"),
                                         ({"cost": "gp"}, "train.cost: 'gp'"),
                                         ({"samples_per_iter": 0}, "train.samples_per_iter: must be >= 1"),
                                         ({"ioc": {"w_u": -1.0}}, "train.ioc.w_u: must be >= 0"),
                                         ({"traj_opt": {"kl_step": -1.0}}, "train.traj_opt.kl_step: must be > 0"),
                                         ({"iterations": 2.5}, "train.iterations: expected an integer"),
                                         ({"kl_step": 0.3}, r"train.kl_step: this setting moved to \[train.traj_opt\]")])
def test_bad_settings_are_one_line_errors(over: dict, words: str) -> None:
    with pytest.raises(UserError, match=words) as err:
        small(**over)
    assert "\n" not in str(err.value)


def test_demos_whose_state_size_does_not_match_the_task(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    episodes = [Episode(states=rng.normal(size=(60, 3)), actions=rng.normal(size=(60, 2)), task="nav",
                        meta={"condition": 0})]
    root = tmp_path / "wrong"
    write_dataset(root, episodes, DatasetSpec(repo_id="local/wrong", fps=20, task_text="nav",
                                              state_names=["a", "b", "c"], action_names=["fx", "fy"], cameras=[]))
    with pytest.raises(UserError) as err:
        train(SMALL, root, None, tmp_path / "run")
    message = str(err.value)
    assert "\n" not in message
    assert str(root) in message and "episode 0" in message and "observation.state" in message
    assert "size 3" in message and "4" in message


def test_eval_of_a_folder_that_is_not_a_run(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="run.json: not found") as err:
        evaluate(EvalSettings(), tmp_path / "empty", tmp_path / "out")
    assert "\n" not in str(err.value)
    with pytest.raises(UserError, match="eval.conditions: 'all'"):
        stage_settings("eval", {"conditions": "all"})
    with pytest.raises(UserError, match="conditions"):
        EvalSettings(conditions="all")


def test_missing_demos_for_a_requested_condition(nav_demos: Path, tmp_path: Path) -> None:
    # condition 7 is one of nav2d's drawn training conditions: fine from random init, not from demos
    with pytest.raises(UserError, match=r"no demonstrations for training condition\(s\) \[7\]"):
        train(small(conditions=[7], init={"source": "demo"}), nav_demos, None, tmp_path / "run")


@pytest.mark.slow
def test_vision_run_on_reach_visual_with_video(tmp_path: Path) -> None:
    """Feature points of the trained encoder enter the state on demo and live frames alike; eval renders mp4s."""
    import av

    from gcl.envs import get_task
    from gcl.envs.base import VIDEO_SIZE
    from gcl.perception import FeatureSettings
    from gcl.pipelines.features import extract_features
    from gcl.pipelines.demos import load_demos, load_live_features
    from gcl.algorithms.rollouts import initial_state

    demos, features = tmp_path / "demos", tmp_path / "features"
    generate_demos("reach_visual", 2, demos, seed=0, image_size=(64, 64))
    extract_features(demos, features, FeatureSettings(autoencoder={"points": 4}, training={"epochs": 2}, seed=0))
    settings = stage_settings("train", {"task": "reach_visual", "conditions": [0], "iterations": 1,
                                        "samples_per_iter": 2, "ioc_steps": 20})
    run = tmp_path / "run"
    train(settings, demos, features, run)
    meta = json.loads((run / "run.json").read_text())
    task = get_task("reach_visual")
    vision = load_live_features(run / run_dir.FEATURES_DIR, task)
    kept = int(vision.encoder.kept.sum())
    assert meta["vision"] and meta["dZ"] == task.dX + 4 * kept
    # the live tracker on the first frame of condition 0 sees what the demo's features saw
    demo_z0 = load_demos(demos, task, vision, features).of_condition(0)[0][0, 0]
    live_z0 = initial_state(task, task.condition("train", 0), vision)
    assert np.allclose(live_z0[: task.dX], demo_z0[: task.dX], atol=1e-6)
    assert np.abs(live_z0[task.dX:task.dX + 2 * kept] - demo_z0[task.dX:task.dX + 2 * kept]).max() < 0.25
    # as a lerobot policy, the points and velocities come in as observation.environment_state
    import torch

    import gcl

    policy = gcl.load_policy(run)
    assert policy.config.env_state_feature.shape == (4 * kept,)
    batch = {"observation.state": torch.as_tensor(live_z0[None, : task.dX]),
             "observation.environment_state": torch.as_tensor(live_z0[None, task.dX:])}
    want = np.clip(run_dir.load_run(run).global_policy.mean(live_z0[None], 0), task.action_low, task.action_high)
    np.testing.assert_allclose(policy.select_action(batch).numpy(), want, rtol=1e-5, atol=1e-6)
    # or as the camera frames, lerobot's float (B, 3, H, W) in [0, 1], tracked by the run's own encoder
    env = task.make_env(task.condition("train", 0))
    try:
        env.reset()
        shots = {c: env.render(c, *vision.image_size) for c in vision.cameras}
    finally:
        env.close()
    policy.reset()
    images = {f"observation.images.{c}": torch.as_tensor(shot).permute(2, 0, 1)[None].float() / 255.0
              for c, shot in shots.items()}
    np.testing.assert_allclose(policy.select_action({"observation.state": batch["observation.state"], **images}).numpy(),
                               want, rtol=1e-5, atol=1e-6)
    with pytest.raises(UserError, match="observation.environment_state: missing .* or the camera images"):
        policy.select_action({"observation.state": batch["observation.state"]})
    # behaviour cloning on the same features: its logged π_θ rollouts see the tracked points too
    bc = stage_settings("train", {"task": "reach_visual", "conditions": [0], "iterations": 1, "ioc": {"method": "bc"}})
    train(bc, demos, features, tmp_path / "bc")
    (point,) = json.loads((tmp_path / "bc" / "tensorboard" / "scalars.json").read_text())
    assert np.isfinite(point["scalars"]["train/global_true_cost"]) and "train/bc_loss" in point["scalars"]

    out = tmp_path / "eval"
    summary = evaluate(EvalSettings(rollouts=1, video=True), run, out)
    assert summary["videos"] == ["videos/train_0.mp4"]
    with av.open(str(out / "videos" / "train_0.mp4")) as container:
        stream = container.streams.video[0]
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    assert stream.codec_context.name == "h264" and len(frames) == task.horizon
    assert frames[0].shape == (*VIDEO_SIZE, 3)  # the view for people, with the policy's input inset


@pytest.mark.slow
def test_resume_after_sigkill_of_a_real_process(nav_demos: Path, tmp_path: Path) -> None:
    """A train process SIGKILLed after a checkpoint resumes to the uninterrupted run's result."""
    import os
    import signal
    import subprocess
    import sys
    import time

    settings = small(iterations=8)
    work = tmp_path / "killed"
    code = ("import sys, torch; torch.set_num_threads(1); from pathlib import Path; from gcl import config; "
            "from gcl.algorithms.settings import TrainSettings; from gcl.pipelines.trainer import train; "
            f"train(config.build(TrainSettings, {config.to_dict(settings)!r}), Path(sys.argv[1]), None, "
            "Path(sys.argv[2]))")
    proc = subprocess.Popen([sys.executable, "-c", code, str(nav_demos), str(work)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while proc.poll() is None and not (work / "ckpt-0002").exists():
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert not (work / "run.json").exists()
    done = load_latest_checkpoint(work)[0]
    assert 2 <= done < 8
    train(settings, nav_demos, None, work, resume=True)
    train(settings, nav_demos, None, tmp_path / "uninterrupted")
    _assert_same_run(tmp_path / "uninterrupted", work)


def test_val_conditions_are_the_first_four_or_the_named_draws(tmp_path: Path) -> None:
    """train --split val runs the first four val draws, whatever training indices the demos hold,
    or the val draws it names, past the fourth too (a tuning study's far-out conditions)."""
    import numpy as np

    from gcl.algorithms.demos import DemoSet
    from gcl.envs import get_task

    task = get_task("nav2d")
    demos = DemoSet(tmp_path, np.zeros((2, task.horizon, task.dX)), np.zeros((2, task.horizon, task.dU)), [0, 7])
    default = gcl_loop.train_conditions(task, TrainSettings(task="nav2d", split="val"), demos)
    assert [c.name for c in default] == [f"nav2d/val/{i}" for i in range(4)]
    named = gcl_loop.train_conditions(task, TrainSettings(task="nav2d", split="val", conditions=[1, 9]), demos)
    assert [c.to_json() for c in named] == [task.condition("val", 1).to_json(), task.condition("val", 9).to_json()]


def test_cost_inputs_name_state_dimensions_and_keep_the_feature_points() -> None:
    """§6.2: the cost sees chosen state dimensions (peg7: the peg points relative to their targets),
    plus with vision every feature-point dimension after the task state."""
    from gcl.envs import get_task

    peg = get_task("peg7")
    # peg7's default (gcl/configs/tasks/peg7.toml) is the 6 target-relative dimensions
    assert gcl_loop.cost_inputs(stage_settings("train", {"task": "peg7"}), peg, peg.dX) == tuple(range(14, 20))
    assert gcl_loop.cost_inputs(stage_settings("train", {"task": "peg7", "cost_inputs": ["all"]}), peg,
                                peg.dX) is None
    # a TrainSettings built in Python has the field default (all), not the task file's
    assert gcl_loop.cost_inputs(TrainSettings(task="peg7"), peg, peg.dX) is None
    reach = get_task("reach_visual")
    picked = gcl_loop.cost_inputs(TrainSettings(task="reach_visual", cost_inputs=("eef_x",)), reach, reach.dX + 4)
    assert picked == (reach.state_names.index("eef_x"), reach.dX, reach.dX + 1, reach.dX + 2, reach.dX + 3)
    with pytest.raises(UserError, match="cost_inputs: elbow") as err:
        gcl_loop.cost_inputs(TrainSettings(task="peg7", cost_inputs=("elbow",)), peg, peg.dX)
    assert "\n" not in str(err.value)
    # the gripper relative to the cube (§6.2's dish cost), as differences of two state dimensions
    lift = get_task("lift")
    i = lift.state_names.index
    relative = gcl_loop.cost_inputs(TrainSettings(task="lift", cost_inputs=("eef_x-cube_x", "cube_z", "eef_vx")),
                                    lift, lift.dX)
    assert relative == (i("eef_vx"), i("cube_z"), (i("eef_x"), i("cube_x")))
    for bad in ("eef_x-elbow", "eef_x-eef_x", "eef_x-cube_x-cube_y"):
        with pytest.raises(UserError, match=f"cost_inputs: {bad}"):
            gcl_loop.cost_inputs(TrainSettings(task="lift", cost_inputs=(bad,)), lift, lift.dX)
    # a dataset task's names may hold "-" themselves (robosuite's object-state)
    names = ("object-state_0_3_0", "robot0_eef_pos_0", "a-b", "b-c", "a", "b", "c")
    assert gcl_loop._input_parts("object-state_0_3_0", names) == ["object-state_0_3_0"]
    assert gcl_loop._input_parts("robot0_eef_pos_0-object-state_0_3_0", names) == ["robot0_eef_pos_0",
                                                                                   "object-state_0_3_0"]
    assert gcl_loop._input_parts("a-b", names) == ["a-b"]
    assert gcl_loop._input_parts("a-b-a", names) == ["a-b", "a"]
    assert gcl_loop._input_parts("a-b-c", names) is None  # (a-b) - c or a - (b-c): ambiguous, refused
