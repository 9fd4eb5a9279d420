"""The ``gcl-pipeline`` command: parses, merges ``--config`` with flags, and calls gcl.pipelines.

Exit status: 0 on success, 2 on a usage error (argparse), 1 on bad input or a failed stage with
one line on stderr (the traceback only with ``--verbose``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tomllib
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcl import __version__
from gcl.errors import UserError

PROG = "gcl-pipeline"
_COMMON = ("config", "output", "force", "seed", "verbose", "online", "command", "resume")

DESCRIPTION = """\
Guided Cost Learning (Finn, Levine & Abbeel, ICML 2016) from demonstrations.

Stages (each cached on disk and rerunnable alone, offline):
  ingest    demonstrations (robosuite/robomimic HDF5, ROS1/ROS2 bags, LeRobot datasets,
            or --generate TASK) -> a LeRobot v3.0 dataset
  features  deep spatial autoencoder feature points from the dataset's camera frames
  train     GCL: learn a cost by sample-based MaxEnt IOC inside linear-Gaussian policy optimisation
  eval      success rates, true costs, learning curves (PNG), videos (mp4, OSMesa), report.json
  run       all four from one TOML config, reusing every stage whose inputs did not change

Settings come from --config FILE (TOML) and are overridden by the flags given.
Example:  gcl-pipeline run --config gcl/configs/demo.toml --output demo_output
"""


def _common(parser: argparse.ArgumentParser, output_help: str) -> None:
    g = parser.add_argument_group("common options")
    g.add_argument("--config", type=Path, metavar="FILE",
                   help="TOML settings; the command's table (e.g. [train]) or top-level keys. Flags override it.")
    g.add_argument("--output", "-o", type=Path, metavar="DIR", help=output_help)
    g.add_argument("--force", action="store_true", help="recompute even if a cached artifact matches; replace DIR")
    g.add_argument("--seed", type=int, default=argparse.SUPPRESS, help="random seed (default: 0)")
    g.add_argument("--verbose", "-v", action="store_true", help="show tracebacks and debug logging")
    g.add_argument("--online", action="store_true",
                   help="allow network access to the Hugging Face hub (default: offline, HF_HUB_OFFLINE=1)")


def _int_list(text: str) -> list[int]:
    """``"0,2"`` -> ``[0, 2]`` (argparse type: a bad item is a usage error)."""
    try:
        return [int(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _opt(parser: argparse.ArgumentParser, *flags: str, **kw: Any) -> None:
    kw.setdefault("default", argparse.SUPPRESS)
    parser.add_argument(*flags, **kw)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("ingest", help="demonstrations -> LeRobot v3.0 dataset",
                       description="Ingest demonstrations into a LeRobot v3.0 dataset (parquet + mp4). INPUT is a "
                       "robosuite or robomimic HDF5 file, a ROS1 .bag / ROS2 bag folder (or a folder of bags, one "
                       "episode each), a LeRobot dataset folder or a repo id in the local hub cache.")
    _opt(p, "input", nargs="?", metavar="INPUT", help="file, folder or repo id (omit with --generate)")
    _opt(p, "--format", choices=["auto", "robosuite", "robomimic", "rosbag", "lerobot"],
         help="input format (default: auto, recognised from the file itself)")
    _opt(p, "--repo-id", dest="repo_id", metavar="ID", help="repo id written into the dataset (default: local/<name>)")
    _opt(p, "--task", metavar="TEXT", help="task text stored with every frame")
    _opt(p, "--fps", type=float, metavar="F", help="frame rate (bags: resampling clock; default: action topic rate)")
    _opt(p, "--camera", dest="cameras", action="append", metavar="NAME", help="camera to keep/render (repeatable)")
    _opt(p, "--image-size", dest="image_size", metavar="HxW", help="rendered/stored image size (default 84x84)")
    _opt(p, "--state-topic", dest="state_topic", metavar="T", help="bag topic with sensor_msgs/JointState")
    _opt(p, "--action-topic", dest="action_topic", metavar="T",
         help="bag topic with Float64MultiArray, JointState or Twist actions")
    _opt(p, "--image-topic", dest="image_topics", action="append", metavar="T[=NAME]",
         help="bag image topic, optionally renamed to camera NAME (repeatable)")
    _opt(p, "--generate", metavar="TASK", help="generate demos with TASK's expert in simulation instead of INPUT")
    _opt(p, "--episodes", type=int, metavar="N", help="number of generated episodes")
    _common(p, "dataset root to write (must not exist unless --force)")

    p = sub.add_parser("features", help="spatial-autoencoder feature points from camera frames",
                       description="Train a deep spatial autoencoder (Finn et al. 2016) on a dataset's frames and "
                       "write per-frame feature points and velocities, or apply a trained one with --encoder.")
    _opt(p, "dataset", nargs="?", metavar="DATASET", help="LeRobot dataset folder (an ingest output)")
    _opt(p, "--camera", metavar="NAME", help="camera to use (default: the dataset's first)")
    _opt(p, "--points", type=int, metavar="K", help="number of feature points (softmax channels)")
    _opt(p, "--epochs", type=int, metavar="N", help="training epochs")
    _opt(p, "--batch-size", dest="batch_size", type=int, metavar="B", help="frames per training batch")
    _opt(p, "--image-size", dest="image_size", metavar="HxW", help="encoder input size (default: the dataset's)")
    _opt(p, "--encoder", type=Path, metavar="DIR", help="apply the encoder of this features folder, no training")
    _opt(p, "--decoder-scale", dest="decoder_scale", type=float, metavar="S",
         help="decoder target size / encoder input size, in (0, 1] (default 0.25: 64x64 frames are "
         "reconstructed at 16x16, as 240 -> 60 in the paper); larger keeps small objects visible to the loss")
    _opt(p, "--slowness-weight", dest="slowness_weight", type=float, metavar="W",
         help="weight of g_slow, the penalty on feature-point accelerations in the training loss "
         "(default 1.0; 0 turns it off)")
    _opt(p, "--lr", type=float, metavar="LR", help="Adam learning rate of the autoencoder (default 0.001)")
    _common(p, "features folder to write")

    p = sub.add_parser("train", help="guided cost learning (Algorithm 1)",
                       description="Learn a cost with sample-based MaxEnt IOC inside KL-constrained optimisation of "
                       "time-varying linear-Gaussian controllers (GCL), or with the RelEnt / PI-IRL baselines.")
    _opt(p, "--task", metavar="TASK", help="nav2d, reacher3, peg7, lift or reach_visual")
    _opt(p, "--demos", type=Path, metavar="DATASET", help="demonstrations (an ingest output)")
    _opt(p, "--features", type=Path, metavar="DIR", help="features folder: the cost sees feature points too")
    _opt(p, "--method", choices=["gcl", "relent", "piirl"], help="IOC method (default gcl)")
    _opt(p, "--cost", choices=["nn", "affine"], help="cost parameterisation (default nn, Eq. 2)")
    _opt(p, "--init", choices=["demo", "random"], help="initial controller (default demo)")
    _opt(p, "--samples-per-iter", dest="samples_per_iter", type=int, metavar="M", help="rollouts per iteration")
    _opt(p, "--iterations", type=int, metavar="I", help="GCL iterations")
    _opt(p, "--conditions", type=_int_list, metavar="C,C,...",
         help="condition indices to learn on (default: the training conditions that have demos; with "
         "--split test all four test conditions)")
    _opt(p, "--split", choices=["train", "test"],
         help="train (default): one cost shared by the training conditions; test: one IOC run per test "
         "condition with every demo, the protocol of paper Fig. 2")
    _opt(p, "--ioc-steps", dest="ioc_steps", type=int, metavar="K", help="cost updates per iteration (default 100)")
    _opt(p, "--kl-step", dest="kl_step", type=float, metavar="EPS",
         help="KL step ε per time step of the policy update (default 1.0; smaller stays nearer q_k)")
    _opt(p, "--wu", type=float, metavar="W",
         help="fixed torque weight w_u of the learned cost, Eq. 2 (default: the task's, 0.05 on nav2d, else 0.01)")
    _opt(p, "--cost-inputs", dest="cost_inputs", type=lambda text: [n for n in text.split(",") if n],
         metavar="NAME,...", help="state dimensions the cost sees, by name, or 'all' (default: the task's; "
         "peg7: the peg points relative to their targets, else all); feature points are always added")
    _opt(p, "--lcr-weight", dest="lcr_weight", type=float, metavar="W",
         help="weight of the lcr regulariser, Eq. 5 (default: the task's, 0 on peg7, else 0.1)")
    _opt(p, "--mono-weight", dest="mono_weight", type=float, metavar="W",
         help="weight of the monotonic demo-cost regulariser, Eq. 6 (default: the task's, 100 on peg7 and "
         "lift, else 1)")
    _opt(p, "--mono-margin", dest="mono_margin", type=float, metavar="M",
         help="g_mono = sum_t max(0, c_t - c_(t-1) - M)^2: 1 lets the demo cost rise by up to 1 per step, -1 "
         "demands a fall of 1 per step (default: the task's, -1 on peg7 and lift, else 1)")
    _opt(p, "--init-variance", dest="init_variance", type=float, metavar="V",
         help="exploration variance of q_0 as a fraction of (half the action range)^2 "
         "(default: the task's, 0.003 on lift, else 0.03)")
    _opt(p, "--maxent", action="store_true", help="max-ent policy objective E[c] - H(q) (default: KL-constrained LQR only)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run from its last checkpoint")
    _common(p, "run folder to write")

    p = sub.add_parser("eval", help="score a trained run: report, learning curves, videos",
                       description="Score the learned controllers (GCL policy) and, with --reoptimize, controllers "
                       "optimised from scratch under the learned cost (GCL reopt).")
    _opt(p, "run", nargs="?", metavar="RUN_DIR", help="a train output folder")
    _opt(p, "--conditions", choices=["train", "test"], help="which conditions to score (default train)")
    _opt(p, "--video", action="store_true", help="render one mp4 per condition with OSMesa")
    _opt(p, "--reoptimize", action="store_true", help="also optimise fresh controllers under the learned cost")
    _common(p, "evaluation folder to write")

    p = sub.add_parser("run", help="ingest -> features -> train -> eval from one config",
                       description="Run every stage from one TOML config with tables [ingest], [features], [train], "
                       "[eval] (and an optional top-level seed). Unchanged stages come from the cache under "
                       "OUTPUT/cache; OUTPUT/<stage> links to each stage's artifact.")
    _common(p, "run root (default: ./gcl_output)")
    return parser


def _load_config(path: Path, command: str) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise UserError(f"{path}: config file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    if command == "run":
        return data
    table = data.get(command)
    if isinstance(table, dict):
        return dict(table) | ({"seed": data["seed"]} if "seed" in data and "seed" not in table else {})
    return {k: v for k, v in data.items() if not isinstance(v, dict)}


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    """Config table, overridden by the flags that were given (argparse leaves the others out)."""
    settings = _load_config(args.config, args.command) if args.config else {}
    settings.update({k: v for k, v in vars(args).items() if k not in _COMMON})
    if "seed" in vars(args):
        settings["seed"] = args.seed
    return settings


def _dispatch(args: argparse.Namespace) -> int:
    from gcl.pipelines import stages

    settings = _settings(args)
    if args.command == "run":
        results = stages.run(settings, args.output or Path("gcl_output"), force=args.force)
        _print_run_summary(results)
        return 0
    if args.output is None:
        raise UserError(f"{args.command}: give --output DIR")
    if args.command == "ingest":
        result = stages.ingest(settings, args.output, force=args.force)
    elif args.command == "features":
        result = stages.features(settings, args.output, force=args.force)
    elif args.command == "train":
        result = stages.train(settings, args.output, force=args.force, resume=args.resume)
    else:
        result = stages.evaluate(settings, args.output, force=args.force)
    print(result.path)
    return 0


def _print_run_summary(results: dict[str, Any]) -> None:
    for name, result in results.items():
        print(f"{name:9s} {'cached' if result.cached else 'built '} {result.path}")
    ev = results.get("eval")
    if ev is None:
        return
    summary = ev.summary
    report = ev.path / "report.json"
    print(f"report: {report}")
    for line in summary.get("lines", []):
        print(line)
    for video in summary.get("videos", []):
        print(f"video: {ev.path / video}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.online:
        os.environ["HF_HUB_OFFLINE"] = "0"
    try:
        return _dispatch(args)
    except UserError as exc:
        if args.verbose:
            traceback.print_exc()
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing half-written was left in place", file=sys.stderr)
        return 130
    except Exception as exc:  # a failed stage: one line, traceback with --verbose
        if args.verbose:
            traceback.print_exc()
        print(f"{PROG}: error: {args.command} failed: {type(exc).__name__}: {exc} (--verbose shows the traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
