"""`make demo`'s config over several seeds: the spread of each variant's success, so the demo's
verdict (q_0 fails, the learned policies succeed) is shown to hold beyond one seed and one machine.

Each seed is the whole pipeline (its own demos, features, cost, controllers, global policy and eval
draws), through the same content-addressed stage cache as `gcl-pipeline run`.

    .venv/bin/python benchmarks/studies/demo_seeds.py [--seeds 0,1,2,3,4] [--config gcl/configs/demo.toml]
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import provenance  # noqa: E402
from benchmarks.common.stats import format_interval, t_interval  # noqa: E402

from gcl.files import write_json
from gcl.pipelines import stages


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--config", type=Path, default=Path(__file__).resolve().parents[2] / "gcl/configs/demo.toml")
    p.add_argument("--output", type=Path, default=Path(__file__).parents[1] / "results" / "demo_seeds")
    args = p.parse_args(argv)
    tables = tomllib.loads(args.config.read_text())
    per_variant: dict[str, list[float]] = {}
    runs = []
    for seed in [int(s) for s in args.seeds.split(",")]:
        out = args.output.absolute() / f"seed{seed}"
        # the eval stage's summary: success per variant, keyed split/variant when several splits are scored
        rates = stages.run({**tables, "seed": seed}, out)["eval"].summary["success_rate"]
        row = {"seed": seed, **rates}
        runs.append(row)
        print(json.dumps(row), flush=True)
        for key, rate in rates.items():
            per_variant.setdefault(key, []).append(rate)
    split = tables.get("eval", {}).get("conditions", "train")
    print(f"\n{args.config.name}: success on its eval conditions ({split}), {len(runs)} seeds, mean and 95 % CI")
    cells = {}
    for variant, values in per_variant.items():
        cell = t_interval(values)
        cells[variant] = cell.to_json() | {"values": values}
        print(f"  {variant:8s} {format_interval(cell, digits=2, scale=100, unit=' %')}   (seeds: "
              + ", ".join(f"{100 * v:.0f}" for v in values) + ")")
    # the demo's claim, seed by seed: each learned policy's success minus q_0's on the same conditions
    margins = {}
    for key in per_variant:
        prefix, _, variant = key.rpartition("/")
        initial = per_variant.get(f"{prefix}/initial" if prefix else "initial")
        if variant == "initial" or initial is None:
            continue
        margins[key] = [b - a for a, b in zip(initial, per_variant[key], strict=True)]
        print(f"  {key} − q_0: " + ", ".join(f"{100 * m:+.0f}" for m in margins[key])
              + f" points (smallest {100 * min(margins[key]):+.0f})")
    write_json(args.output.absolute() / "demo_seeds.json",
               {**provenance(), "config": str(args.config), "runs": runs, "cells": cells, "margins": margins})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
