"""The ``gcl-pipeline`` command: parses, merges ``--config`` with flags, and calls gcl.pipelines.

Exit status: 0 on success, 2 on a usage error (argparse), 1 on bad input or a failed stage with
one line on stderr (the traceback only with ``--verbose``), 130 on Ctrl-C and 143 on SIGTERM: both
end through KeyboardInterrupt, so the stage's partial work is removed (train's is kept for
``--resume``) and one line says so.
"""

from __future__ import annotations

import argparse
import errno
import os
import signal
import sys
import tomllib
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from gcl import __version__, config
from gcl.errors import Terminated, UserError, check_terminated, clear_terminated, terminate
from gcl.pipelines.config import (
    METHODS,
    STAGE_INPUTS,
    STAGE_SETTINGS,
    check_settings,
    resolve_config_paths,
    stage_settings,
)

PROG = "gcl-pipeline"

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
                   help="TOML settings: the command's table (e.g. [train] with [train.ioc], ...) or, without "
                   "one, the whole file. Flags override it.")
    g.add_argument("--output", "-o", type=Path, metavar="DIR", help=output_help)
    g.add_argument("--force", action="store_true", help="recompute even if a cached artifact matches; replace DIR")
    g.add_argument("--verbose", "-v", action="store_true", help="show tracebacks and debug logging")
    g.add_argument("--online", action="store_true",
                   help="allow network access to the Hugging Face hub (default: offline, HF_HUB_OFFLINE=1)")


def _stage_parser(sub: Any, name: str, help: str, description: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help, description=description, usage=f"{PROG} {name} [options]",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    config.add_flags(p, STAGE_SETTINGS[name], table_name=name)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = _stage_parser(sub, "ingest", "demonstrations -> LeRobot v3.0 dataset",
                      "Ingest demonstrations into a LeRobot v3.0 dataset (parquet + mp4). INPUT is a robosuite\n"
                      "or robomimic HDF5 file, a ROS1 .bag / ROS2 bag folder (or a folder of bags, one episode\n"
                      "each), a LeRobot dataset folder or a repo id in the local hub cache.\n"
                      "Settings: the [ingest] table of --config, or these flags.")
    p.add_argument("input", nargs="?", default=argparse.SUPPRESS, metavar="INPUT",
                   help="file, folder or repo id (omit with --generate)")
    _common(p, "dataset root to write (must not exist unless --force)")

    p = _stage_parser(sub, "features", "spatial-autoencoder feature points from camera frames",
                      "Train a deep spatial autoencoder (Finn et al. 2016) on a dataset's frames and write\n"
                      "per-frame feature points and velocities, or apply a trained one with --encoder.\n"
                      "Settings: [features], [features.autoencoder], [features.training], [features.pruning];\n"
                      "a nested setting's flag is --TABLE.NAME, e.g. --autoencoder.points 8.")
    p.add_argument("dataset", nargs="?", default=argparse.SUPPRESS, metavar="DATASET",
                   help="LeRobot dataset folder (an ingest output)")
    _common(p, "features folder to write")

    p = _stage_parser(sub, "train", "guided cost learning (Algorithm 1)",
                      "Learn a cost with sample-based MaxEnt IOC inside KL-constrained optimisation of\n"
                      "time-varying linear-Gaussian controllers (GCL), or with the RelEnt / PI-IRL baselines.\n"
                      "Settings: [train], [train.init] (q_0), [train.ioc] (cost learner), [train.traj_opt]\n"
                      "(trajectory update), [train.dynamics_prior]; a nested setting's flag is --TABLE.NAME,\n"
                      "e.g. --ioc.method relent --traj-opt.kl-step 0.3. The defaults shown are the fields';\n"
                      "gcl/configs/tasks/<task>.toml holds a task's own learner defaults, merged under yours.")
    p.add_argument("--method", dest="ioc.method", default=argparse.SUPPRESS, choices=tuple(METHODS),
                   help="the same as --ioc.method: gcl, relent, piirl, or bc (behaviour cloning)")
    p.add_argument("--demos", type=Path, default=argparse.SUPPRESS, metavar="DATASET",
                   help="demonstrations (an ingest output)")
    p.add_argument("--features", type=Path, default=argparse.SUPPRESS, metavar="DIR",
                   help="features folder: the cost and the controllers see feature points too")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run from its last checkpoint (its settings must match; "
                   "iterations may grow)")
    _common(p, "run folder to write")

    p = _stage_parser(sub, "eval", "score a trained run: report, learning curves, videos",
                      "Score the learned controllers (GCL policy) and, with --reoptimize, controllers optimised\n"
                      "from scratch under the learned cost (GCL reopt). Settings: [eval] or these flags.")
    p.add_argument("run", nargs="?", default=argparse.SUPPRESS, metavar="RUN_DIR", help="a train output folder")
    _common(p, "evaluation folder to write")

    p = sub.add_parser("run", help="ingest -> features -> train -> eval from one config",
                       usage=f"{PROG} run --config FILE [--STAGE.NAME VALUE ...] [options]",
                       description="Run every stage from one TOML config with tables [ingest], [features], [train], "
                       "[eval] (and their nested tables; an optional top-level seed). Unchanged stages come from "
                       "the cache under OUTPUT/cache; OUTPUT/<stage> links to each stage's artifact. Every "
                       "setting of the config is also a flag --STAGE.NAME (--train.iterations 2, "
                       "--train.ioc.method relent, --eval.count 3), which overrides the file.")
    p.add_argument("--seed", type=int, default=argparse.SUPPRESS,
                   help="seed of every stage that does not set one (default: each stage's, 0)")
    p.add_argument("--resume", action="store_true",
                   help="continue the train stage an interrupted run left under OUTPUT/cache/train "
                   "(its settings must match; iterations may grow)")
    _common(p, "run root (default: ./gcl_output)")
    p.add_argument("--ingest.input", dest="ingest.input", default=argparse.SUPPRESS, metavar="INPUT",
                   help="the demonstrations to ingest (file, folder or repo id; [ingest] input)")
    for stage, cls in STAGE_SETTINGS.items():
        config.add_flags(p, cls, prefix=f"{stage}.", table_name=stage)
    return parser


def _load_config(path: Path, command: str) -> dict[str, Any]:
    """The command's settings from ``path``; relative paths in it are resolved against its folder."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise UserError(f"{path}: config file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    base = path.absolute().parent
    if command == "run":
        return {k: resolve_config_paths(k, v, base) if k in STAGE_SETTINGS and isinstance(v, dict) else v
                for k, v in data.items()}
    table = data.get(command)
    if isinstance(table, dict):
        table = resolve_config_paths(command, table, base)
        return table | ({"seed": data["seed"]} if "seed" in data and "seed" not in table else {})
    others = sorted(set(data) & set(STAGE_SETTINGS))
    if others:
        raise UserError(f"{path}: no [{command}] table (it has [{'], ['.join(others)}])")
    return resolve_config_paths(command, data, base)


def _run_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--STAGE.NAME`` flags given to ``run``, as config tables ready for :func:`config.merge`."""
    given = vars(args)
    out: dict[str, Any] = {}
    for stage, cls in STAGE_SETTINGS.items():
        mine = argparse.Namespace(**{k[len(stage) + 1:]: v for k, v in given.items() if k.startswith(f"{stage}.")})
        flags = config.given_flags(mine, cls)
        if stage == "ingest" and "input" in vars(mine):
            flags["input"] = mine.input
        if flags:
            out[stage] = flags
    return out


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    """Config table, overridden by the flags that were given (argparse leaves the others out)."""
    try:
        settings = _load_config(args.config, args.command) if args.config else {}
        if args.command == "run":
            settings = config.merge(settings, _run_flags(args))
            settings |= {"seed": args.seed} if "seed" in vars(args) else {}
            check_settings(args.command, settings)  # every table, before any input is read
        else:
            flags = config.given_flags(args, STAGE_SETTINGS[args.command])
            flags |= {k: getattr(args, k) for k in STAGE_INPUTS[args.command] if k in vars(args)}
            settings = config.merge(settings, flags)
        return settings
    except UserError as exc:
        if args.config:
            raise UserError(f"{args.config}: {exc}") from None
        raise


def _built(args: argparse.Namespace, raw: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """The command's settings dataclass, built once, and its input paths."""
    from gcl.pipelines import stages

    inputs = {k: raw.pop(k) for k in STAGE_INPUTS[args.command] if k in raw}
    try:
        if args.command == "train":
            if "demos" not in inputs:
                raise UserError("train: give the demonstrations with --demos DATASET")
            return stages.train_settings(raw, inputs["demos"]), inputs
        return stage_settings(args.command, raw), inputs
    except UserError as exc:
        if args.config:
            raise UserError(f"{args.config}: {exc}") from None
        raise


def _dispatch(args: argparse.Namespace) -> int:
    from gcl.pipelines import stages

    raw = _settings(args)
    if args.command == "run":
        results = stages.run(raw, args.output or Path("gcl_output"), force=args.force, resume=args.resume)
        _print_run_summary(results)
        return 0
    settings, inputs = _built(args, raw)
    if args.output is None:
        raise UserError(f"{args.command}: give --output DIR")
    if args.command == "ingest":
        result = stages.ingest(settings, args.output, source=inputs.get("input"), force=args.force)
    elif args.command == "features":
        if "dataset" not in inputs:
            raise UserError("features: give the DATASET folder")
        result = stages.features(settings, inputs["dataset"], args.output, force=args.force)
    elif args.command == "train":
        result = stages.train(settings, inputs["demos"], args.output, features=inputs.get("features"),
                              force=args.force, resume=args.resume)
    else:
        if "run" not in inputs:
            raise UserError("eval: give the RUN_DIR of a train stage")
        result = stages.evaluate(settings, inputs["run"], args.output, force=args.force)
        for line in result.summary.get("table", []):
            print(line)
        print(f"report: {result.path / 'report.json'}")
        for note in _video_lines(result):
            print(note)
    print(result.path)
    return 0


def _video_lines(result: Any) -> list[str]:
    return [f"video: {result.path / v}" for v in result.summary.get("videos", [])]


def _print_run_summary(results: dict[str, Any]) -> None:
    for name, result in results.items():
        print(f"{name:9s} {'cached' if result.cached else 'built '} {result.path}")
    ev = results.get("eval")
    if ev is None:
        return
    summary = ev.summary
    report = ev.path / "report.json"
    print(f"report: {report}")
    for line in summary.get("table") or summary.get("lines", []):
        print(line)
    for note in _video_lines(ev):
        print(note)


def _on_sigterm(signum: int, frame: Any) -> None:
    # Once only: a second SIGTERM must not interrupt the cleanup that the first one started.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    terminate()


def _dropping_terminated(hook: Callable[[Any], None]) -> Callable[[Any], None]:
    """``hook`` for every unraisable exception but a SIGTERM's: one that lands in a ``__del__`` is
    raised again at the next commit point (:func:`gcl.errors.check_terminated`), not a traceback."""
    def drop(unraisable: Any) -> None:
        if not isinstance(unraisable.exc_value, Terminated):
            hook(unraisable)
    return drop


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.online:
        os.environ["HF_HUB_OFFLINE"] = "0"
    hook = sys.unraisablehook
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals to the caller
        previous = None
    else:
        sys.unraisablehook = dropping = _dropping_terminated(hook)
    try:
        return _run(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
            if sys.unraisablehook is dropping:  # not once an error line quietened it
                sys.unraisablehook = hook
            clear_terminated()


def _run(args: argparse.Namespace) -> int:
    try:
        code = _dispatch(args)
        check_terminated()  # a SIGTERM that Python dropped (in a __del__) after the last commit point
        return code
    except UserError as exc:
        if args.verbose:
            traceback.print_exc()
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        what = "terminated" if isinstance(exc, Terminated) else "interrupted"
        kept = " (train keeps its partial run for --resume)" if args.command in ("train", "run") else ""
        print(f"{PROG}: {what}; nothing half-written was left in place{kept}", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except OSError as exc:
        if args.verbose:
            traceback.print_exc()
        _quiet_after_error()
        if exc.errno == errno.ENOSPC:
            where = f" writing {exc.filename}" if exc.filename else ""
            print(f"{PROG}: error: {args.command}: no space left on the device{where}; nothing half-written was "
                  "left in place", file=sys.stderr)
        else:
            print(f"{PROG}: error: {args.command} failed: {exc} (--verbose shows the traceback)", file=sys.stderr)
        return 1
    except Exception as exc:  # a failed stage: one line, traceback with --verbose
        if args.verbose:
            traceback.print_exc()
        _quiet_after_error()
        print(f"{PROG}: error: {args.command} failed: {type(exc).__name__}: {exc} (--verbose shows the traceback)",
              file=sys.stderr)
        return 1


def _quiet_after_error() -> None:
    """After the one error line, objects torn down half-built (e.g. a dataset writer's ``__del__`` on
    a full disk) must not print tracebacks of their own."""
    sys.unraisablehook = lambda unraisable: None


if __name__ == "__main__":
    sys.exit(main())
