"""docs/results.md's generator (benchmarks/paper/results.py): ``--only`` reruns one section and
keeps the others as the file has them, each saying which command generated it.

The repository root goes on sys.path, as when a benchmark script runs by its path.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common.stats import t_interval  # noqa: E402
from benchmarks.paper import results  # noqa: E402

EARLIER = """# Results

- command: `results.py --workers 2`
- commit: `abc1234`
- date: 2026-12-18 07:17 UTC

## Fig. 2: final metric on test conditions [0, 1] (lower is better)

| a fig2 row |

## Table 1: success rate on test conditions [0, 1] (higher is better)

| a table1 row |

## GCL global against BC on random conditions

| a random row |

## Where the paper's ordering does not hold, or BC is ahead

- Fig. 2, nav2d from demo init: BC (79.5) is ahead of GCL (96.4).
- Table 1, lift (nn): BC (40 %) is ahead of GCL policy (0 %).
"""


def _arm(success: float) -> dict:
    return {"success": success, "reward": 10.0, "horizon": 39}


def _dataset(gcl: list[float], bc: list[float]) -> dict:
    per_seed = [{"seed": s, "global": _arm(g), "bc": _arm(b), "at_least": {"global": g >= b, "bc": True}}
                for s, (g, b) in enumerate(zip(gcl, bc, strict=True))]
    return {"count": 12, "eval_seed": 4242, "conditions": "random", "seeds": list(range(len(gcl))),
            "variant": "global", "arms": {"global": {}, "bc": {"ioc": {"method": "bc"}}}, "per_seed": per_seed,
            "cells": {"global": {"success": t_interval(gcl), "reward": t_interval([10.0] * len(gcl))},
                      "bc": {"success": t_interval(bc), "reward": t_interval([10.0] * len(bc))}},
            "at_least": {"global": sum(g >= b for g, b in zip(gcl, bc, strict=True)), "bc": len(gcl)}}


def test_only_one_section_keeps_the_others_with_their_provenance() -> None:
    args = argparse.Namespace(demos=12, valid=2)
    lines = results.body(None, None, None, None, None, _dataset([0.5, 0.6], [0.9, 0.8]), args, EARLIER)
    text = "\n".join(lines)
    for row in ("| a fig2 row |", "| a table1 row |", "| a random row |"):
        assert text.count(row) == 1
    assert text.count("_Kept from an earlier generation of this file: commit `abc1234`") == 3
    assert "## GCL global against BC on a robomimic-schema Lift file" in text
    assert "| mean ± 95 % CI |" in text
    # the kept sections' exceptions stay, and the rerun section adds its own
    assert "- Fig. 2, nav2d from demo init: BC (79.5) is ahead of GCL (96.4)." in text
    assert "- Table 1, lift (nn): BC (40 %) is ahead of GCL policy (0 %)." in text
    assert "- Lift file, random starts: BC (" in text
    # a second --only run keeps the first one's provenance lines, not a second copy
    again = "\n".join(results.body(None, None, None, None, None, _dataset([0.9, 0.9], [0.5, 0.6]), args,
                                   "- commit: `def5678`\n" + text))
    assert again.count("_Kept from") == 3 and "def5678" not in again.replace("- commit: `def5678`", "")
    assert "- Lift file" not in again


def _manipulation(gcl: list[float], bc: list[float], q0: list[float], relent: list[float] | None = None) -> dict:
    arms = {"global": gcl, "bc": bc, "q_0": q0} | ({"relent": relent} if relent is not None else {})
    per_seed = [{"seed": s, **{a: {"success": v[s], "metric": 0.01} for a, v in arms.items()},
                 "at_least": gcl[s] >= bc[s], "above_q0": gcl[s] >= q0[s] + 0.25}
                | ({"above_relent": gcl[s] >= relent[s]} if relent is not None else {}) for s in range(len(gcl))]
    row = {"task": "lift", "metric": "final_distance", "per_seed": per_seed,
           "cells": {a: {"success": t_interval(v), "metric": t_interval([0.01] * len(v))} for a, v in arms.items()},
           **{k: sum(p[k] for p in per_seed) for k in ("at_least", "above_q0", "above_relent") if k in per_seed[0]}}
    return {"count": 20, "eval_seed": 4242, "seeds": list(range(len(gcl))), "episodes": 25, "margin": 0.25,
            "tasks": ["lift"], "features": None, "relent": relent is not None, "rows": [row],
            "build_seconds": {"global": [1.0], "bc": [1.0]}}


def test_the_manipulation_section_checks_bc_and_q0() -> None:
    args = argparse.Namespace(demos=12, valid=2)
    text = "\n".join(results.body(None, None, None, None, None, None, args, EARLIER,
                                  _manipulation([0.9, 0.6], [1.0, 0.5], [0.3, 0.5])))
    assert "## Manipulation: GCL global against BC and q_0 on random conditions" in text
    assert "| lift (final distance) | 0 | 90 % / 0.01 | 100 % / 0.01 | 30 % / 0.01 | no | yes |" in text
    assert "| 1 of 2 seeds | 1 of 2 seeds |" in text
    # the global policy's mean (75 %) is BC's and 35 points above q_0's (40 %): no exception
    assert "- Manipulation," not in text
    behind = "\n".join(results.body(None, None, None, None, None, None, args, EARLIER,
                                    _manipulation([0.5, 0.5], [1.0, 0.9], [0.4, 0.4])))
    assert "- Manipulation, lift: BC (95" in behind and "less than 25 points above q_0 (40" in behind


def test_the_manipulation_section_scores_relent_when_it_ran() -> None:
    args = argparse.Namespace(demos=12, valid=2)
    text = "\n".join(results.body(None, None, None, None, None, None, args, EARLIER,
                                  _manipulation([0.9, 0.6], [1.0, 0.5], [0.3, 0.5], relent=[0.5, 0.8])))
    assert "| RelEnt global: success / metric | global ≥ BC | global ≥ q_0 + 25 | global ≥ RelEnt |" in text
    assert "| lift (final distance) | 1 | 60 % / 0.01 | 50 % / 0.01 | 50 % / 0.01 | 80 % / 0.01 | yes | no | no |" in text
    assert "| 1 of 2 seeds | 1 of 2 seeds | 1 of 2 seeds |" in text
    assert "RelEnt (`--ioc.method relent`" in text
    # RelEnt's mean (65 %) is below GCL's (75 %): no exception; above it, one
    assert "RelEnt's global policy" not in text
    behind = "\n".join(results.body(None, None, None, None, None, None, args, EARLIER,
                                    _manipulation([0.9, 0.6], [1.0, 0.5], [0.3, 0.5], relent=[1.0, 0.9])))
    assert "- Manipulation, lift: RelEnt's global policy (95" in behind


def test_table1_says_why_bc_is_ahead_from_the_training_success() -> None:
    # seed 0: GCL's controllers reached BC's success and lost it; seed 1: level with BC (no line);
    # seed 2: they never got as far as BC
    cells = {c: {"per_seed": v, "interval": t_interval(v)} for c, v in
             (("bc", [1.0, 1.0, 0.5]), ("gcl_global", [0.0, 1.0, 0.0]), ("gcl_policy", [1.0, 1.0, 1.0]))}
    row = {"task": "reach_visual", "cost": "nn", "cells": cells, "verdict": "holds",
           "gcl_training_success": [[0.3, 1.0, 0.9, 0.0], [0.2, 1.0], [0.1, 0.2, 0.3]]}
    lines = [ln for ln in results.exceptions(None, {"rows": [row], "seeds": [0, 1, 2]}) if "Table 1" in ln]
    assert len(lines) == 1 and "GCL global" in lines[0]  # the policy is not behind BC: no line of its own
    assert "got there and lost it" in lines[0] and "seed 0 (BC 100 %, GCL global 0 %" in lines[0]
    assert "peaked at 100 % at iteration 2 and ended at 0 %" in lines[0]
    assert "never led" in lines[0] and "seed 2 (BC 50 %" in lines[0] and "seed 1 " not in lines[0]
    # a result written before the training success was kept: the line without the why
    old = {**row, "gcl_training_success": []}
    assert [ln for ln in results.exceptions(None, {"rows": [old], "seeds": [0, 1, 2]}) if "Why" in ln] == []
    # a gap under 25 points on every seed is within one condition's rollouts: no reason claimed
    close = {**row, "cells": {**cells, "gcl_global": {"per_seed": [0.9, 1.0, 0.4], "interval": t_interval([0.9, 1.0, 0.4])}}}
    line = [ln for ln in results.exceptions(None, {"rows": [close], "seeds": [0, 1, 2]}) if "GCL global" in ln][0]
    assert "under 25 points on every seed" in line and "Why" not in line


def test_fig2_says_why_bc_is_ahead_from_the_learning_curves() -> None:
    # lower is better. seed 0: GCL's controllers got below BC's 80 and rose again; seed 1: GCL ahead of
    # BC (no entry); seed 2: its curve never reached BC's metric
    cells = {c: {"per_seed": v, "interval": t_interval(v)} for c, v in
             (("bc", [80.0, 80.0, 80.0]), ("gcl", [95.0, 75.0, 100.0]), ("relent", [120.0, 120.0, 120.0]))}
    curves = {"GCL": [[(0, 130.0), (5, 78.0), (10, 95.0)], [(0, 120.0), (5, 90.0), (10, 75.0)],
                      [(0, 140.0), (5, 110.0), (10, 100.0)]]}
    row = {"task": "nav2d", "init": "demo", "cells": cells, "curves": curves, "verdict": "holds"}
    lines = [ln for ln in results.exceptions({"rows": [row], "seeds": [3, 4, 5]}, None) if "BC" in ln]
    assert len(lines) == 1 and "is ahead of GCL (" in lines[0]
    assert "rose again" in lines[0] and "seed 3 (BC 80, GCL 95; its controllers' samples were best at 78 after 5" \
        in lines[0]
    assert "never led" in lines[0] and "within the protocol's 2 iterations" in lines[0] and "seed 5 (BC 80" in lines[0]
    assert "seed 4 " not in lines[0]
    # no curves (a result from before they were kept): the line without the why
    bare = {**row, "curves": {}}
    assert [ln for ln in results.exceptions({"rows": [bare], "seeds": [3, 4, 5]}, None) if "Why" in ln] == []


def test_the_manipulation_section_says_why_bc_is_ahead_from_the_controllers() -> None:
    # seed 0: BC 40 points ahead, the controllers still at 100 % on their training conditions (π_θ's
    # transfer falls short); seed 1: 30 points ahead, the controllers fell to 20 %
    result = _manipulation([0.5, 0.5], [0.9, 0.8], [0.1, 0.1])
    for p, curve in zip(result["rows"][0]["per_seed"], ([1.0, 0.6, 1.0], [1.0, 0.9, 0.2]), strict=True):
        p["gcl_training_success"] = curve
    line = [ln for ln in results.exceptions(None, None, manipulation=result) if "BC (" in ln][0]
    assert "what falls short is the global policy" in line and "seed 0 (BC 90 %, GCL global 50 %; its controllers " \
        "100 % on their training conditions at the end, 100 % at best)" in line
    assert "lost success on their own training conditions too, on seed 1 (BC 80 %" in line
    # a gap under 25 points: no reason claimed
    close = _manipulation([0.8, 0.8], [0.9, 0.9], [0.1, 0.1])
    for p in close["rows"][0]["per_seed"]:
        p["gcl_training_success"] = [1.0]
    line = [ln for ln in results.exceptions(None, None, manipulation=close) if "BC (" in ln][0]
    assert line.endswith("The gap is under 25 points on every seed.")


def test_a_random_conditions_gap_in_the_metric_alone_gets_no_success_reason() -> None:
    result = _manipulation([1.0, 1.0], [1.0, 1.0], [0.1, 0.1])
    row = result["rows"][0]
    row["cells"]["bc"]["metric"] = t_interval([0.005, 0.005])  # BC's final distance is lower (better)
    for p in row["per_seed"]:
        p["gcl_training_success"] = [1.0]
    line = [ln for ln in results.exceptions(None, None, random=result) if "Random conditions" in ln][0]
    assert line == "- Random conditions, lift: BC is ahead of GCL global in mean final distance."
