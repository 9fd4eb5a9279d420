"""A copy of a LeRobot v3.0 dataset with per-frame feature points added as lerobot's
``observation.environment_state`` (float32: the kept points, then their velocities, each coordinate
named in the feature's ``names``), written with lerobot's own dataset tools
(``dataset_tools.add_features``). lerobot types that key ENV (``dataset_to_policy_features``) and its
policies read it beside ``observation.state`` (ACT, Diffusion: ``config.env_state_feature``); any
other ``observation.*`` vector would be a STATE feature those policies ignore. Its statistics are in
``meta/stats.json`` for normalisation.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from gcl.errors import UserError
from gcl.files import staged_directory

ENV_STATE_KEY = "observation.environment_state"  # lerobot's OBS_ENV_STATE


def check_target(source: Path | str, output: Path | str, features: Path | str | None = None) -> None:
    """UserError unless ``output`` is a new folder apart from ``source`` (and from the features
    folder ``features``): neither equal to, inside nor holding it."""
    out = Path(output).absolute().resolve()
    if Path(output).exists():
        raise UserError(f"{output}: --write-dataset: output exists already")
    for what, other in (("the dataset", source), ("the features folder", features)):
        if other is None:
            continue
        o = Path(other).absolute().resolve()
        if out == o or o in out.parents or out in o.parents:
            raise UserError(f"{output}: --write-dataset: must lie apart from {what} {other}")


def _episode_rows(root: Path) -> dict[int, int]:
    """episode_index -> number of frames, from the dataset's data files."""
    files = sorted((root / "data").glob("*/*.parquet"))
    if not files:
        raise UserError(f"{root}: data: no parquet files")
    ep = np.concatenate([pq.read_table(f, columns=["episode_index"]).column("episode_index").to_numpy() for f in files])
    values, counts = np.unique(ep, return_counts=True)
    return {int(e): int(n) for e, n in zip(values, counts)}


def _check_no_env_state(root: Path) -> None:
    info = root / "meta" / "info.json"
    try:
        features = json.loads(info.read_text()).get("features", {})
    except (OSError, ValueError) as exc:
        raise UserError(f"{info}: unreadable ({exc})") from None
    if ENV_STATE_KEY in features:
        raise UserError(f"{root}: {ENV_STATE_KEY}: the dataset has this feature already; --write-dataset "
                        "writes the feature points there")


def write_feature_dataset(source: Path | str, output: Path | str,
                          episodes: dict[int, tuple[np.ndarray, np.ndarray]],
                          point_names: Sequence[str], velocity_names: Sequence[str]) -> Path:
    """Write ``output``: the dataset at ``source`` plus ``observation.environment_state``, whose rows
    are [points, velocities] from ``episodes`` (episode_index -> (points (T, D), velocities (T, D)),
    frames in order), named ``point_names + velocity_names``. Staged: ``output`` appears complete or
    not at all. The ``meta/gcl_*`` files (ingest's provenance) are copied as they are."""
    from lerobot.datasets.compute_stats import aggregate_stats, get_feature_stats
    from lerobot.datasets.dataset_tools import add_features
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.utils import load_stats, write_stats

    source, output = Path(source), Path(output)
    check_target(source, output)
    d = len(point_names)
    if len(velocity_names) != d:
        raise ValueError(f"{len(point_names)} point names but {len(velocity_names)} velocity names")
    if d == 0:
        raise UserError(f"{output}: --write-dataset: no kept feature points to write")
    _check_no_env_state(source)
    for e, n in _episode_rows(source).items():
        if e not in episodes:
            raise UserError(f"{source}: episode {e}: no feature points for it")
        for which in episodes[e]:
            if np.shape(which) != (n, d):
                raise UserError(f"{source}: episode {e}: features: shape {np.shape(which)}, the dataset has "
                                f"{n} frames of {d} kept coordinates")
    tables = {e: np.concatenate([np.asarray(a, dtype=np.float32) for a in pv], axis=1)
              for e, pv in episodes.items()}

    def value(row, episode, frame):
        # lerobot's add_features calls this per row (episode_index, frame_index in the episode)
        return tables[int(episode)][int(frame)]

    info = {"dtype": "float32", "shape": [2 * d], "names": [*point_names, *velocity_names]}
    with staged_directory(output) as target:
        dataset = LeRobotDataset(repo_id=f"local/{source.name}", root=source, video_backend="pyav")
        add_features(dataset, {ENV_STATE_KEY: (value, info)}, output_dir=target, repo_id=f"local/{output.name}")
        # add_features keeps the statistics of the features that were there; those of the new one
        # come from lerobot's own per-episode statistics, aggregated as lerobot does.
        stats = load_stats(target) or {}
        per_episode = [{ENV_STATE_KEY: get_feature_stats(tables[e], axis=0, keepdims=False)} for e in sorted(tables)]
        stats |= aggregate_stats(per_episode)
        write_stats(stats, target)
        for extra in sorted((source / "meta").glob("gcl_*")):
            dest = target / "meta" / extra.name
            if extra.is_dir():
                shutil.copytree(extra, dest)
            else:
                shutil.copy2(extra, dest)
    return output
