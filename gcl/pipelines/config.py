"""The settings of every stage, one home each (``gcl-pipeline <stage> --help`` is generated from them).

A stage's settings nest the settings of the components it wires, as TOML tables::

    [train]                 the GCL loop (Algorithm 1): task, iterations, M, K, split, ...
    [train.init]            q_0 (gcl.policy.InitSettings)
    [train.ioc]             the cost learner, Algorithm 2 and Eq. 2 (gcl.ioc.IOCSettings)
    [train.traj_opt]        the KL-constrained trajectory update (gcl.policy.TrajOptSettings)
    [train.dynamics_prior]  the GMM dynamics prior (gcl.policy.DynamicsPriorSettings)
    [features]              the features stage, with [features.autoencoder], [features.training],
                            [features.pruning] (gcl.perception)
    [ingest], [eval]

Each setting's default is written once, in its dataclass field. Per-task learner defaults are data:
``gcl/configs/tasks/<task>.toml`` holds a ``[train]`` table merged under the user's settings, so the
order is: field default < task file < config file < flag.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcl import config
from gcl.algorithms.executor import parse_ray_address
from gcl.algorithms.settings import TrainSettings
from gcl.config import check, setting
from gcl.datasets.options import IngestSettings
from gcl.datasets.sources.lerobot_source import REPO_ID
from gcl.errors import UserError
from gcl.ioc.settings import METHODS
from gcl.perception.settings import FeatureSettings
from gcl.splits import Split, parse_splits

TASK_DEFAULTS_DIR = Path(__file__).resolve().parent.parent / "configs" / "tasks"


@dataclass(frozen=True)
class EvalSettings:
    """Settings of ``gcl-pipeline eval``."""

    conditions: tuple[Split, ...] = setting((Split.TRAIN,), parse=parse_splits, metavar="SPLIT[,SPLIT]",
                              help="which conditions to score: the trained ones (train), the fixed val or "
                              "test ones, or --count draws from the task's distribution (random, seeded by "
                              "--seed, never a fixed condition); several, comma-separated, are scored "
                              "alike and reported split by split (e.g. train,random)")
    count: int = setting(20, low=1, high=100_000, help="with --conditions random or val: how many conditions "
                         "(val: the first COUNT of the task's fixed val draws)")
    rollouts: int = setting(5, low=1, high=100_000, help="rollouts per condition and variant")
    video: bool = setting(False, help="render one mp4 per condition with OSMesa")
    reoptimize: bool = setting(False, help="also optimise fresh controllers from q_0 under the learned cost "
                               "(GCL reopt, paper Table 1)")
    reopt_iterations: int = setting(5, low=1, high=10_000, help="policy steps of the reoptimisation")
    seed: int = setting(0, help="random seed of the scored rollouts and of the random conditions")
    workers: int | None = setting(None, low=1, high=4096, help="scoring worker processes, or Ray actors with "
                                  "--ray-address (none: one per core, at most one per condition; 1: in this "
                                  "process); the report does not depend on it")
    ray_address: str | None = setting(None, parse=parse_ray_address, metavar="ADDR",
                                      help="score the conditions on Ray actors: local, auto or HOST:PORT (the run "
                                      "folder and the output must be at the same paths on every node)")

    def __post_init__(self) -> None:
        check(self)


STAGE_SETTINGS: dict[str, type] = {"ingest": IngestSettings, "features": FeatureSettings, "train": TrainSettings,
                                   "eval": EvalSettings}

# Keys of configs written for the flat layout, and where each lives now.
MOVED: dict[str, str] = {
    "train.method": "[train.ioc] method",
    "train.lr": "[train.ioc] learning_rate",
    "train.wu": "[train.ioc] w_u",
    "train.lcr_weight": "[train.ioc] lcr_weight",
    "train.mono_weight": "[train.ioc] mono_weight",
    "train.mono_margin": "[train.ioc] mono_margin",
    "train.hidden_units": "[train.ioc] hidden (two sizes, e.g. [42, 42])",
    "train.feature_size": "[train.ioc] features",
    "train.demo_batch": "[train.ioc] demo_batch_size",
    "train.sample_batch": "[train.ioc] sample_batch_size",
    "train.kl_step": "[train.traj_opt] kl_step",
    "train.maxent": "[train.traj_opt] max_ent",
    "train.min_step_mult": "[train.traj_opt] min_step_mult",
    "train.max_step_mult": "[train.traj_opt] max_step_mult",
    "train.init": "[train.init] source",
    "train.init_variance": "[train.init] variance",
    "train.init_ridge": "[train.init] ridge",
    "features.points": "[features.autoencoder] points",
    "features.channels": "[features.autoencoder] channels",
    "features.batch_norm": "[features.autoencoder] batch_norm",
    "features.temperature": "[features.autoencoder] temperature",
    "features.decoder_scale": "[features.autoencoder] decoder_scale",
    "features.epochs": "[features.training] epochs",
    "features.batch_size": "[features.training] batch_size",
    "features.lr": "[features.training] lr",
    "features.slowness_weight": "[features.training] slowness_weight",
    "features.image_size": "[features.autoencoder] image_size",
}


def task_defaults(task: str) -> dict[str, Any]:
    """The ``[train]`` table of ``gcl/configs/tasks/<task>.toml`` (empty when the task has none)."""
    path = TASK_DEFAULTS_DIR / f"{task}.toml"
    if not path.is_file():
        return {}
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    unknown = sorted(set(data) - {"train"})
    if unknown:
        raise UserError(f"{path}: unknown table(s) {', '.join(unknown)}; a task file holds [train] only")
    return dict(data.get("train") or {})


def stage_settings(stage: str, raw: Mapping[str, Any], defaults: str | None = None) -> Any:
    """The settings of ``stage`` from a (nested) mapping; for ``train`` the learner defaults of the task
    (or of ``defaults``, the name of a task file such as ``robosuite_Lift``) go under it."""
    cls = STAGE_SETTINGS[stage]
    if stage == "train":
        name = defaults or raw.get("task")
        if isinstance(name, str):
            raw = config.merge(task_defaults(name), raw)
    return config.build(cls, raw, stage, MOVED)


STAGE_INPUTS = {"ingest": ("input",), "features": ("dataset",), "train": ("demos", "features"), "eval": ("run",)}


def _relative_to(value: Any, base: Path, repo_id_ok: bool) -> Any:
    """``value`` (a path written in a config file) resolved against the file's folder ``base``; a
    non-path value is left for the settings check to refuse, and with ``repo_id_ok`` an ``owner/name``
    that names no file beside the config stays a hub repo id."""
    if not isinstance(value, (str, Path)) or not str(value):
        return value
    path = Path(value).expanduser()
    if path.is_absolute():
        return str(path)
    if repo_id_ok and not (base / path).exists() and REPO_ID.match(str(value)):
        return value
    return str(base / path)


def resolve_config_paths(stage: str, table: Mapping[str, Any], base: Path) -> dict[str, Any]:
    """``stage``'s config table with its relative input paths and path settings resolved against
    ``base``, the config file's folder, so a config means the same from any working folder."""
    out = copy.deepcopy(dict(table))
    for key in STAGE_INPUTS[stage]:
        if key in out:
            out[key] = _relative_to(out[key], base, repo_id_ok=stage == "ingest")
    for parts in config.path_leaves(STAGE_SETTINGS[stage]):
        node: Any = out
        for part in parts[:-1]:
            node = node.get(part) if isinstance(node, Mapping) else None
        if isinstance(node, dict) and parts[-1] in node:
            node[parts[-1]] = _relative_to(node[parts[-1]], base, repo_id_ok=False)
    return out


def check_settings(command: str, raw: Mapping[str, Any]) -> None:
    """Build the settings a command will use (every table of a ``run`` config), so a bad value is
    reported before any input is read or hashed."""
    if command != "run":
        stage_settings(command, {k: v for k, v in raw.items() if k not in STAGE_INPUTS[command]})
        return
    seed = raw.get("seed")
    for stage in STAGE_SETTINGS:
        table_ = raw.get(stage)
        if isinstance(table_, Mapping):
            table_ = {k: v for k, v in table_.items() if k not in STAGE_INPUTS[stage] and k != "enabled"}
            stage_settings(stage, ({"seed": seed} if seed is not None and "seed" not in table_ else {}) | table_)
