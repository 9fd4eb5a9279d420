"""What the paper-comparison benchmarks share: content-addressed stage runs and ``--train-set``."""

from __future__ import annotations

import json
from pathlib import Path

from gcl.pipelines import stages


def cached_stage(plan: stages.Plan, root: Path) -> Path:
    """Run a planned stage into ``root/cache/<stage>/<key16>`` (reused when it is already there)."""
    target = root / "cache" / plan.spec.name / plan.spec.key()[:16]
    return stages.execute(plan, target).path


def train_overrides(pairs: list[str]) -> dict:
    """``KEY=VALUE`` pairs as (nested) train settings: a dotted key names a table's setting
    (``ioc.lcr_weight=0`` → ``{"ioc": {"lcr_weight": 0}}``); a value is read as JSON, else kept as a string."""
    out: dict = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"--train-set: {pair!r}: expected KEY=VALUE")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        *tables, name = key.split(".")
        node = out
        for table in tables:
            node = node.setdefault(table, {})
        node[name] = parsed
    return out
