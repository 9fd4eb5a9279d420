"""A copy of a LeRobot v3.0 dataset with per-frame feature points added as two state features,
``observation.feature_points`` and ``observation.feature_velocities`` (float32, one value per
kept coordinate), written with lerobot's own dataset tools (``dataset_tools.add_features``), so
lerobot's loaders, tools and policies see them as state inputs (any ``observation.*`` vector is a
STATE feature to a lerobot policy; their statistics are in ``meta/stats.json`` for normalisation).
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from gcl.errors import UserError
from gcl.files import staged_directory

POINTS_KEY = "observation.feature_points"
VELOCITIES_KEY = "observation.feature_velocities"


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


def write_feature_dataset(source: Path | str, output: Path | str,
                          episodes: dict[int, tuple[np.ndarray, np.ndarray]],
                          point_names: Sequence[str], velocity_names: Sequence[str]) -> Path:
    """Write ``output``: the dataset at ``source`` plus ``observation.feature_points`` and
    ``observation.feature_velocities``, whose rows come from ``episodes`` (episode_index ->
    (points (T, D), velocities (T, D)), frames in order). Staged: ``output`` appears complete or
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
    for e, n in _episode_rows(source).items():
        if e not in episodes:
            raise UserError(f"{source}: episode {e}: no feature points for it")
        for which in episodes[e]:
            if np.shape(which) != (n, d):
                raise UserError(f"{source}: episode {e}: features: shape {np.shape(which)}, the dataset has "
                                f"{n} frames of {d} kept coordinates")
    tables = {e: tuple(np.asarray(a, dtype=np.float32) for a in pv) for e, pv in episodes.items()}

    def column(which: int):
        # lerobot's add_features calls this per row (episode_index, frame_index in the episode)
        return lambda row, episode, frame: tables[int(episode)][which][int(frame)]

    infos = {POINTS_KEY: {"dtype": "float32", "shape": [d], "names": list(point_names)},
             VELOCITIES_KEY: {"dtype": "float32", "shape": [d], "names": list(velocity_names)}}
    values = {POINTS_KEY: column(0), VELOCITIES_KEY: column(1)}
    with staged_directory(output) as target:
        dataset = LeRobotDataset(repo_id=f"local/{source.name}", root=source, video_backend="pyav")
        add_features(dataset, {k: (values[k], infos[k]) for k in infos}, output_dir=target,
                     repo_id=f"local/{output.name}")
        # add_features keeps the statistics of the features that were there; those of the new ones
        # come from lerobot's own per-episode statistics, aggregated as lerobot does.
        stats = load_stats(target) or {}
        per_episode = [{key: get_feature_stats(tables[e][which], axis=0, keepdims=False)
                        for which, key in enumerate(infos)} for e in sorted(tables)]
        stats |= aggregate_stats(per_episode)
        write_stats(stats, target)
        for extra in sorted((source / "meta").glob("gcl_*")):
            dest = target / "meta" / extra.name
            if extra.is_dir():
                shutil.copytree(extra, dest)
            else:
                shutil.copy2(extra, dest)
    return output
