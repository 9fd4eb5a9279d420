"""The condition splits (docs/contracts.md): a task's fixed training, validation and test conditions
(paper §6.1: "different starting conditions"), and random draws from its start distribution.

One registry: the settings' choices, a task's draw streams and evaluation's rollout streams come
from here. A :class:`Split` is a ``str`` (``Split.TEST == "test"``), so JSON, TOML and the CLI read
and write it as its name.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum
from typing import Any


class Split(StrEnum):
    TRAIN = "train"  # the conditions with demos (and MDGPS's further draws of the training stream)
    VAL = "val"  # fixed draws for tuning only (docs/tuning.md), never reported
    TEST = "test"  # the fixed held-out conditions that results are reported on
    RANDOM = "random"  # ``eval --conditions random``: draws with the eval seed, never a fixed condition


FIXED = (Split.TRAIN, Split.VAL, Split.TEST)  # a task's own conditions: the splits train runs on
EVAL = (Split.TRAIN, Split.VAL, Split.TEST, Split.RANDOM)  # the splits eval scores
# Seed-stream numbers, fixed orders: each is part of the random streams of every artifact.
DRAW_STREAMS = (Split.TRAIN, Split.VAL, Split.RANDOM)  # a task's condition draws
EVAL_STREAMS = (Split.TRAIN, Split.TEST, Split.VAL, Split.RANDOM)  # evaluation's rollouts per condition


def parse_splits(value: Any, allowed: tuple[Split, ...] = EVAL) -> tuple[Split, ...]:
    """One split name or several (``train,random``, or a list): the splits, each once."""
    names: Iterable[Any] = value if isinstance(value, (list, tuple)) else str(value).split(",")
    out = []
    for name in (str(v).strip() for v in names):
        if name not in allowed:
            raise ValueError(f"{name!r} is not one of {', '.join(allowed)}")
        out.append(Split(name))
    if len(set(out)) != len(out):
        raise ValueError(f"{','.join(out)!r} names a split twice")
    return tuple(out)
