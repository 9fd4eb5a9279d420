"""Paper Fig. 2's grid (benchmarks/paper/paper_fig2.py) on a tiny case: every column it reports,
BC's included, comes out of the stages it runs (each through the stage cache)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.paper import paper_fig2  # noqa: E402


def test_the_grid_scores_gcl_its_global_policy_and_bc(tmp_path: Path) -> None:
    p = argparse.ArgumentParser()
    paper_fig2.add_arguments(p)
    args = p.parse_args(["--tasks", "nav2d", "--methods", "gcl,bc", "--inits", "demo", "--seeds", "0",
                         "--iterations", "1", "--samples-per-iter", "2", "--ioc-steps", "2", "--conditions", "0",
                         "--episodes", "2"])
    result = paper_fig2.collect(args, tmp_path, 1)
    (row,) = result["rows"]
    assert set(row["cells"]) == {"gcl", "global", "bc"}
    for cell in row["cells"].values():
        (value,) = cell["per_seed"]
        assert value > 0  # nav2d's true cost of a whole trajectory
    # GCL's learning curve: q_0's samples, then the final controller's
    assert [samples for samples, _ in row["curves"]["GCL"][0]] == [0.0, 2.0]


def test_each_task_learns_from_its_own_demo_count_unless_one_is_given() -> None:
    p = argparse.ArgumentParser()
    paper_fig2.add_arguments(p)
    default, given = p.parse_args([]), p.parse_args(["--episodes", "3"])
    assert paper_fig2.episodes(default, "peg7") == paper_fig2.EPISODES["peg7"]
    assert paper_fig2.episodes(default, "nav2d") == paper_fig2.DEFAULT_EPISODES
    assert paper_fig2.episodes(given, "peg7") == paper_fig2.episodes(given, "nav2d") == 3
