"""Run both paper reproductions (Fig. 2 and Table 1), GCL's global policy against BC on random
conditions, and the same on a robomimic-schema Lift file's random starts, and write docs/results.md
from what they measure.

docs/results.md is generated only by this command, never edited by hand: its header holds the exact
command, the commit (``-dirty`` when the working tree has changes), the date and the machine; then
one table per figure, every cell the mean ± the half-width of a 95 % Student-t interval over the
seeds (benchmarks/common/stats.py) with n, and the rows where the paper's ordering does not hold. A full
run also refreshes the block of README.md between ``<!-- results:begin -->`` and
``<!-- results:end -->`` from the same text, so the README quotes this file.

    .venv/bin/python benchmarks/paper/results.py [--quick] [--workers 2] [--output benchmarks/results]

``--only SECTION`` reruns one section and keeps the others as the file has them, each kept section
marked with the command, commit and date that generated it.

``--quick`` is a smoke test of the whole pipeline (2 seeds; Fig. 2 on nav2d from demo init with 2
iterations, Table 1 on reach_visual with the NN cost, one condition, one iteration of 2 samples and a
3-epoch autoencoder; the random-conditions comparison on nav2d with 2 GCL iterations and 2 draws): its
header says so, and it leaves the README as it is.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import gcl  # noqa: F401  (process defaults before mujoco)

import numpy as np

from gcl.files import replacing, write_json

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repo root, so that a script run by its path imports benchmarks.*
from benchmarks.common.bench_common import REPO, commit  # noqa: E402
from benchmarks.common.stats import format_interval  # noqa: E402
from benchmarks.paper import bc_vs_global, paper_fig2, paper_table1  # noqa: E402
from benchmarks.studies import dataset_random_starts  # noqa: E402

SCRIPT = Path(__file__).resolve().relative_to(REPO).as_posix()  # this script, as the recorded command names it

RESULTS_MD = REPO / "docs" / "results.md"
README = REPO / "README.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

QUICK_FIG2 = ["--tasks", "nav2d", "--inits", "demo", "--seeds", "0,1", "--iterations", "2"]
QUICK_TABLE1 = ["--tasks", "reach_visual", "--costs", "nn", "--seeds", "0,1", "--iterations", "1",
                "--samples-per-iter", "2", "--ioc-steps", "20", "--epochs", "3", "--rollouts", "1",
                "--reopt-iterations", "1", "--conditions", "0"]
QUICK_RANDOM = ["--tasks", "nav2d", "--seeds", "0,1", "--iterations", "2", "--count", "2"]
QUICK_DATASET = ["--seeds", "0,1", "--demos", "4", "--valid", "1", "--iterations", "1", "--count", "2"]
# the manipulation tasks at issue 31's check: 25 demos, the task defaults, random conditions
MANIPULATION = ["--tasks", "reach_visual,lift", "--episodes", "25", "--relent"]  # the longer runs first
QUICK_MANIPULATION = ["--tasks", "lift", "--episodes", "4", "--seeds", "0,1", "--iterations", "1", "--count", "2"]
SECTIONS = ("fig2", "table1", "random", "manipulation", "dataset")
TITLES = {"fig2": "Fig. 2", "table1": "Table 1", "random": "GCL global against BC on random conditions",
          "manipulation": "Manipulation: GCL global against BC and q_0 on random conditions",
          "dataset": "GCL global against BC on a robomimic-schema Lift file"}
EXCEPTIONS_TITLE = "Where the paper's ordering does not hold, or BC is ahead"
# the exceptions list's lines of each section start so (a kept section keeps its own)
EXCEPTION_PREFIX = {"fig2": "- Fig. 2,", "table1": "- Table 1,", "random": "- Random conditions,",
                    "manipulation": "- Manipulation,", "dataset": "- Lift file,"}
METRIC_TEXT = {"true_cost": "true cost", "final_distance": "final distance, m"}


def percent(cell: Any) -> str:
    """A success rate's cell in whole percent."""
    return format_interval(cell, scale=100, unit=" %", decimals=0)


def fig2_table(result: dict) -> list[str]:
    columns = paper_fig2.COLUMNS
    lines = ["| task (metric) | init | " + " | ".join(paper_fig2.LABEL[c] for c in columns)
             + " | paper's ordering (GCL below RelEnt and PI-IRL) |",
             "|---|---|" + "---|" * len(columns) + "---|"]
    for row in result["rows"]:
        cells = [f"{format_interval(row['cells'][c]['interval'])} (n={row['cells'][c]['interval'].n})"
                 if c in row["cells"] else "-" for c in columns]
        task = (f"{row['task']} ({METRIC_TEXT.get(row['metric'], row['metric'])}; expert demos "
                f"{row['reference']:.3g})")
        lines.append(f"| {task} | {row['init']} | " + " | ".join(cells) + f" | {row['verdict']} |")
    for row in result["rows"]:
        if row["task"] == "peg7":
            counts = ", ".join(f"{paper_fig2.LABEL[c]} {sum(v < paper_fig2.PEG_HOLE_DEPTH for v in cell['per_run'])}"
                               f" of {len(cell['per_run'])}" for c, cell in row["cells"].items())
            lines.append(f"\npeg7, {row['init']} init: runs (seed × test condition) whose peg ended below the "
                         f"{paper_fig2.PEG_HOLE_DEPTH} m hole depth: {counts}.")
    return lines


def table1_table(result: dict) -> list[str]:
    columns = paper_table1.COLUMNS
    lines = ["| task (cost) | " + " | ".join(paper_table1.LABEL[c] for c in columns)
             + " | paper's ordering (GCL policy > GCL reopt > RelEnt; GCL policy > q_0) |",
             "|---|" + "---|" * len(columns) + "---|"]
    for row in result["rows"]:
        cells = [f"{percent(row['cells'][c]['interval'])} "
                 f"(n={row['cells'][c]['interval'].n})" if c in row["cells"] else "-" for c in columns]
        lines.append(f"| {row['task']} ({row['cost']}) | " + " | ".join(cells) + f" | {row['verdict']} |")
    samples = {paper_table1.LABEL[c]: "/".join(map(str, cell["samples"]))
               for c, cell in (result["rows"][0]["cells"].items() if result["rows"] else ())}
    rollouts = {paper_table1.LABEL[c]: "/".join(map(str, cell["rollouts_per_condition"]))
                for c, cell in (result["rows"][0]["cells"].items() if result["rows"] else ())}
    lines.append("\nIOC samples per run: " + ", ".join(f"{k} {v}" for k, v in samples.items())
                 + ". Scored rollouts per condition and seed: " + ", ".join(f"{k} {v}" for k, v in rollouts.items())
                 + " (π_θ and BC act by their mean: one deterministic rollout).")
    return lines


def exceptions(fig2: dict | None, table1: dict | None, random: dict | None = None,
               dataset: dict | None = None, manipulation: dict | None = None) -> list[str]:
    """Rows where the paper's ordering does not hold, and where BC is ahead of GCL."""
    lines = []
    for row in (manipulation or {"rows": []})["rows"]:
        ours, bc, q0 = (row["cells"][a]["success"] for a in ("global", "bc", "q_0"))
        if bc.mean > ours.mean:
            lines.append(" ".join([f"- Manipulation, {row['task']}: BC ({percent(bc)}) is ahead of GCL global "
                                   f"({percent(ours)}) in mean success.", *random_why(row)]))
        if ours.mean < q0.mean + manipulation["margin"]:
            lines.append(f"- Manipulation, {row['task']}: GCL global ({percent(ours)}) is less than "
                         f"{100 * manipulation['margin']:.0f} points above q_0 ({percent(q0)}).")
        relent = row["cells"].get("relent", {}).get("success")
        if relent is not None and relent.mean > ours.mean:
            lines.append(f"- Manipulation, {row['task']}: RelEnt's global policy ({percent(relent)}) is ahead of "
                         f"GCL global ({percent(ours)}) in mean success.")
    if dataset is not None:
        bc = dataset["cells"]["bc"]["success"]
        for arm in (a for a in dataset["arms"] if a != "bc"):
            ours = dataset["cells"][arm]["success"]
            if bc.mean > ours.mean:
                lines.append(f"- Lift file, random starts: BC ({percent(bc)}) is ahead of GCL {arm} ({percent(ours)}) "
                             "in mean success.")
    random = random or {"rows": []}
    fig2 = fig2 or {"rows": []}
    table1 = table1 or {"rows": []}
    for row in fig2["rows"]:
        if row["verdict"].startswith("does not hold"):
            lines.append(f"- Fig. 2, {row['task']} from {row['init']} init: {row['verdict']}.")
    for row in table1["rows"]:
        if row["verdict"].startswith("does not hold"):
            lines.append(f"- Table 1, {row['task']} ({row['cost']}): {row['verdict']}.")
    for row in fig2["rows"]:
        cells = row["cells"]
        for ours in ("gcl", "global"):
            if ours in cells and "bc" in cells and cells["bc"]["interval"].mean < cells[ours]["interval"].mean:
                lines.append(" ".join([f"- Fig. 2, {row['task']} from {row['init']} init: BC "
                                       f"({format_interval(cells['bc']['interval'])}) is ahead of "
                                       f"{paper_fig2.LABEL[ours]} ({format_interval(cells[ours]['interval'])}).",
                                       *fig2_why(row, ours, fig2["seeds"])]))
    for row in table1["rows"]:
        cells = row["cells"]
        for ours in ("gcl_policy", "gcl_global"):
            if ours in cells and "bc" in cells and cells["bc"]["interval"].mean > cells[ours]["interval"].mean:
                lines.append(" ".join([f"- Table 1, {row['task']} ({row['cost']}): BC "
                                       f"({percent(cells['bc']['interval'])}) is ahead of "
                                       f"{paper_table1.LABEL[ours]} ({percent(cells[ours]['interval'])}).",
                                       *table1_why(row, ours, table1["seeds"])]))
    for row in random["rows"]:
        ours, bc = row["cells"]["global"], row["cells"]["bc"]
        behind = [what for what, worse in (("success", bc["success"].mean > ours["success"].mean),
                                           (row["metric"].replace("_", " "), bc["metric"].mean < ours["metric"].mean))
                  if worse]
        if behind:
            # the why reads success: a gap in the metric alone gets none
            lines.append(" ".join([f"- Random conditions, {row['task']}: BC is ahead of GCL global in mean "
                                   f"{' and '.join(behind)}.", *(random_why(row) if "success" in behind else [])]))
    return lines


def why_lines(groups: dict[str, list[str]], texts: dict[str, str]) -> list[str]:
    """One sentence per reason that has seeds, in ``groups``' order: the first "Why: ...", the
    others "And ..."."""
    kinds = [k for k in groups if groups[k]]
    return [("Why: " if i == 0 else "And ") + texts[k] + "; ".join(groups[k]) + "." for i, k in enumerate(kinds)]


def table1_why(row: dict, ours: str, seeds: list[int]) -> list[str]:
    """Why BC is ahead on a Table 1 row, from the runs: per seed where BC's success is 25 points or
    more above ``ours``, whether GCL's controllers reached BC's success on their own samples during
    training and lost it (the cost learned later led them off), or never reached it (the learned cost
    never led there); a smaller gap is within one test condition's rollouts and gets no reason."""
    bc, mine = row["cells"]["bc"]["per_seed"], row["cells"][ours]["per_seed"]
    training = row.get("gcl_training_success") or []
    if len(training) != len(seeds):  # a result written before the training success was kept
        return []
    groups: dict[str, list[str]] = {"lost": [], "never": [], "kept": []}
    for seed, b, m, curve in zip(seeds, bc, mine, training, strict=True):
        if b - m < 0.25 or not curve:
            continue
        peak = int(np.argmax(curve))
        entry = (f"seed {seed} (BC {100 * b:.0f} %, {paper_table1.LABEL[ours]} {100 * m:.0f} %; its controllers' "
                 f"success on their own samples peaked at {100 * curve[peak]:.0f} % at iteration {peak + 1} "
                 f"and ended at {100 * curve[-1]:.0f} %)")
        reached = curve[peak] >= b - 1e-9
        groups["lost" if reached and curve[peak] - curve[-1] >= 0.25 else "kept" if reached else "never"].append(entry)
    texts = {"lost": "GCL's controllers got there and lost it as the cost kept changing, on ",
             "never": "the learned cost never led GCL's controllers as far as BC's regression of the demos' "
                      "actions, on ",
             "kept": "GCL's controllers kept BC's success on their own samples, but the scored policy did not, on "}
    out = why_lines(groups, texts)
    return out or ["The gap is under 25 points on every seed (within one test condition's rollouts)."]


def fig2_why(row: dict, ours: str, seeds: list[int]) -> list[str]:
    """Why BC's final metric is below ``ours`` on a Fig. 2 row (lower is better), from GCL's learning
    curves (its controllers' metric on their own samples, iteration by iteration): per seed where BC
    is ahead, whether the controllers got below BC's metric during training and rose above it again,
    or never got there within the protocol's iterations."""
    bc, mine = row["cells"]["bc"]["per_seed"], row["cells"][ours]["per_seed"]
    curves = row.get("curves", {}).get(paper_fig2.LABEL["gcl"]) or []
    if len(curves) != len(seeds) or len(bc) != len(seeds):
        return []
    groups: dict[str, list[str]] = {"lost": [], "never": []}
    for seed, b, m, curve in zip(seeds, bc, mine, curves, strict=True):
        if b >= m or not curve:
            continue
        values = [v for _, v in curve]
        best = int(np.argmin(values))
        groups["lost" if values[best] <= b else "never"].append(
            f"seed {seed} (BC {b:.3g}, {paper_fig2.LABEL[ours]} {m:.3g}; its controllers' samples were best at "
            f"{values[best]:.3g} after {curve[best][0]:.0f} samples and ended at {values[-1]:.3g})")
    texts = {"lost": "GCL's controllers got below BC's metric on their own samples and rose again as the cost kept "
                     "changing, on ",
             "never": f"within the protocol's {len(curves[0]) - 1} iterations the learned cost never led GCL's "
                      "controllers to BC's metric, on "}
    return why_lines(groups, texts)


def random_why(row: dict) -> list[str]:
    """Why BC's success on random conditions is ahead of GCL's global policy, from the GCL run's
    history: per seed where BC is 25 points or more ahead, whether the run's controllers still
    succeeded on their own training conditions at the end (then what falls short is π_θ on
    conditions no controller trained on) or had lost their success there too."""
    groups: dict[str, list[str]] = {"held": [], "fell": []}
    for p in row["per_seed"]:
        curve = p.get("gcl_training_success") or []
        b, m = p["bc"]["success"], p["global"]["success"]
        if b - m < 0.25 or not curve:
            continue
        entry = (f"seed {p['seed']} (BC {100 * b:.0f} %, GCL global {100 * m:.0f} %; its controllers "
                 f"{100 * curve[-1]:.0f} % on their training conditions at the end, {100 * max(curve):.0f} % at best)")
        groups["held" if curve[-1] >= b - 1e-9 else "fell"].append(entry)
    texts = {"held": "GCL's controllers kept their success on their own training conditions, so what falls short "
                     "is the global policy on conditions no controller trained on, on ",
             "fell": "GCL's controllers lost success on their own training conditions too, on "}
    if not any(groups.values()) and any(p.get("gcl_training_success") for p in row["per_seed"]):
        return ["The gap is under 25 points on every seed."]
    return why_lines(groups, texts)


def dataset_build_seconds(dataset: dict) -> dict[str, list[float]]:
    """Train + eval seconds per arm of the Lift-file section (stage manifests)."""
    return {arm: [p[arm]["train_seconds"] + p[arm]["eval_seconds"] for p in dataset["per_seed"]]
            for arm in dataset["arms"]}


def run_costs(fig2: dict | None, table1: dict | None, random: dict | None = None,
              dataset: dict | None = None, manipulation: dict | None = None) -> str:
    """Mean build time per run (train + eval, from the stage manifests, so cached runs count too;
    for the random-conditions comparison, train only)."""
    parts = []
    lift = None if dataset is None else {"build_seconds": dataset_build_seconds(dataset)}
    for name, result in (("Fig. 2", fig2), ("Table 1", table1), ("random conditions", random),
                         ("manipulation", manipulation), ("Lift file", lift)):
        if result is None:
            continue
        costs = ", ".join(f"{k} {sum(v) / len(v):.0f} s × {len(v)}" for k, v in result["build_seconds"].items() if v)
        parts.append(f"{name}: {costs}")
    return "; ".join(parts)


def not_run(title: str) -> list[str]:
    return [f"## {title}", "", f"**Not run in this file** (`--only`); `.venv/bin/python {SCRIPT}` "
            "runs every section.", ""]


def earlier_sections(text: str) -> tuple[dict[str, list[str]], list[str]]:
    """docs/results.md as it stands: each section's lines by its key (a section generated by an
    earlier command gets a line saying which, unless it has one), and its exceptions list."""
    lines = text.splitlines()
    provenance = {k: next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith(f"- {k}:")), "unknown")
                  for k in ("command", "commit", "date")}
    kept: dict[str, list[str]] = {}
    current: str | None = None
    for line in lines:
        if line.startswith("## "):
            heading = line[3:]
            current = "exceptions" if heading.startswith(EXCEPTIONS_TITLE) else next(
                (k for k, t in TITLES.items() if heading.startswith(t)), heading)
            kept[current] = []
        if current is not None:
            kept[current].append(line)
    for key, section in kept.items():
        if key != "exceptions" and not any(ln.startswith("_Kept from") for ln in section):
            section[1:1] = ["", f"_Kept from an earlier generation of this file: commit {provenance['commit']}, "
                                f"{provenance['date']}, {provenance['command']}._"]
    exception_lines = [ln for ln in kept.pop("exceptions", []) if ln.startswith("- ")]
    # a section that the earlier file did not run holds no result to keep
    return {k: v for k, v in kept.items()
            if k in TITLES and not any(ln.startswith("**Not run in this file**") for ln in v)}, exception_lines


def body(fig2: dict | None, table1: dict | None, fig2_args: argparse.Namespace,
         table1_args: argparse.Namespace, random: dict | None = None, dataset: dict | None = None,
         dataset_args: argparse.Namespace | None = None, earlier: str | None = None,
         manipulation: dict | None = None) -> list[str]:
    """The tables and the exceptions (what the README quotes); a section not run is kept from
    ``earlier`` (the file as it was) when it has one, else says it was not run."""
    kept, kept_exceptions = earlier_sections(earlier) if earlier else ({}, [])
    ran = {"fig2": fig2, "table1": table1, "random": random, "manipulation": manipulation, "dataset": dataset}
    built = {"fig2": lambda: fig2_section(fig2, fig2_args), "table1": lambda: table1_section(table1, table1_args),
             "random": lambda: random_section(random), "manipulation": lambda: manipulation_section(manipulation),
             "dataset": lambda: dataset_section(dataset, dataset_args)}
    out: list[str] = []
    for key in SECTIONS:
        if ran[key] is not None:
            out += built[key]()
        elif key in kept:
            out += kept[key] if kept[key][-1] == "" else [*kept[key], ""]
        else:
            out += not_run(TITLES[key])
    listed = exceptions(fig2, table1, random, dataset, manipulation)
    listed += [ln for ln in kept_exceptions
               if any(ln.startswith(EXCEPTION_PREFIX[k]) for k in SECTIONS if ran[k] is None and k in kept)]
    return [*out, f"## {EXCEPTIONS_TITLE}", "",
            *(listed or ["- none: the paper's ordering holds in every row, and BC is behind GCL everywhere."])]


def fig2_demos(fig2: dict, fig2_args: argparse.Namespace) -> str:
    """How many expert demos each task's runs learned from ("25", or "nav2d 25, peg7 8")."""
    counts = fig2.get("episodes") or {}
    if not counts:
        return str(fig2_args.episodes)
    if len(set(counts.values())) == 1:
        return str(next(iter(counts.values())))
    return ", ".join(f"{t} {n}" for t, n in counts.items())


def fig2_section(fig2: dict, fig2_args: argparse.Namespace) -> list[str]:
    return [
        f"## Fig. 2: final metric on test conditions {fig2['conditions']} (lower is better)", "",
        f"Expert demos on the training conditions: {fig2_demos(fig2, fig2_args)}; one IOC run per test condition; "
        f"iterations × samples per iteration: {fig2_args.iterations} × {fig2_args.samples_per_iter}; "
        f"seeds {fig2['seeds']}. "
        "GCL, RelEnt and PI-IRL: the final controller of each run (the history's last record); GCL global: "
        "the global policy of the GCL runs; BC: behaviour cloning of the same demos (no init: the same runs "
        "in both init rows).", "",
        *fig2_table(fig2), "",
    ]


def demo_spread(table1_args: argparse.Namespace) -> str:
    """Where each task's Table 1 demos are recorded: so many training conditions, or its fixed ones."""
    from gcl.envs import get_task

    parts = []
    for task in table1_args.tasks.split(","):
        n = paper_table1.demo_conditions(table1_args, task)
        fixed = len(get_task(task).fixed_conditions("train"))
        parts.append(f"{task} {n} training conditions" if n else f"{task} its {fixed} fixed training conditions")
    return ", ".join(parts)


def table1_section(table1: dict, table1_args: argparse.Namespace) -> list[str]:
    return [
        f"## Table 1: success rate on test conditions {table1['conditions']} (higher is better)", "",
        f"Demos: {table1_args.episodes}, recorded on {demo_spread(table1_args)}; one IOC run per test "
        "condition; iterations × samples per iteration: "
        f"{table1_args.iterations} × {table1_args.samples_per_iter}; q_0 demo-fitted and noisy; ε "
        f"{table1_args.kl_step}; scored rollouts per condition of a controller: {table1_args.rollouts}; GCL "
        f"reopt: policy steps from q_0 under GCL's final cost: {table1_args.reopt_iterations}; the vision "
        f"task's costs: {', '.join(table1_args.costs.split(','))}; seeds {table1['seeds']}.", "",
        *table1_table(table1), "",
    ]


def random_section(random: dict) -> list[str]:
    return [
        "## GCL global against BC on random conditions", "",
        "Learning from the same demos, on conditions neither has seen. "
        f"Per seed: {random.get('episodes', 8)} expert demos on the task's training conditions, GCL with the task's defaults (the global "
        f"policy on) and BC on the same demos, both scored on the same {random['count']} random conditions "
        f"(eval seed {random['eval_seed']} + seed), one rollout of the policy's mean each; seeds "
        f"{random['seeds']}. Success, then the task's metric (lower is better).", "",
        *bc_vs_global.table(random), "",
    ]


def manipulation_section(result: dict) -> list[str]:
    vision = [t for t in result["tasks"] if t in bc_vs_global.VISION_TASKS]
    seeing = (f" {', '.join(vision)} learns its feature points from its demos' frames first (features settings "
              f"`{result['features']}`), and both its GCL and its BC act on them (state and feature points)."
              if vision else "")
    return [
        f"## {TITLES['manipulation']}", "",
        f"Issue 31's check, on the reported seeds. Per seed: {result['episodes']} expert demos on the task's "
        "training conditions, GCL with the task's defaults (`train --task T --demos D`, the global policy on) and BC "
        f"on the same demos, scored on the same {result['count']} random conditions (eval seed {result['eval_seed']} "
        "+ seed), one rollout each; q_0 is the GCL run's demo-fitted controller of the nearest training condition, "
        f"by its noisy rollouts; seeds {result['seeds']}.{seeing}"
        + (" RelEnt (`--ioc.method relent`: its cost learned from q_0's samples alone, §6.1) runs the same MDGPS "
           "and is scored by its global policy." if result.get("relent") else "")
        + " Success, then the final distance (m; lower is better).", "",
        *bc_vs_global.table(result), "",
    ]


def dataset_section(dataset: dict, args: argparse.Namespace) -> list[str]:
    return [
        f"## {TITLES['dataset']}", "",
        "The user's own demonstrations, scored where no demo started. Per seed: a Lift file of "
        f"{args.demos} scripted successful demos in robomimic's schema (its last {args.valid} the valid mask), "
        "ingested, then GCL with the dataset task's defaults (`train --demos DS`, no `--task`; the global "
        "policy on) and BC of the same demos, both scored by their global policy on the same "
        f"{dataset['count']} starts drawn from robosuite's own initializer (the cube's placement sampler and the "
        f"robot's initialization noise; eval seed {dataset['eval_seed']} + seed), one rollout each; seeds "
        f"{dataset['seeds']}. Success, then the env's reward summed over the horizon T "
        "(`benchmarks/studies/dataset_random_starts.py`).", "",
        *dataset_random_starts.table(dataset), "",
    ]


def write_readme_block(lines: list[str], header: str) -> bool:
    """Replace README.md's block between the markers; False when the markers are missing."""
    text = README.read_text(encoding="utf-8")
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        return False
    block = "\n".join([BEGIN, header, "", *[line.replace("## ", "### ", 1) for line in lines], END])
    with replacing(README) as tmp:
        tmp.write_text(text[:start] + block + text[end + len(END):], encoding="utf-8")
    return True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="smoke test (minutes): 2 seeds, nav2d and reach_visual only, 1-2 iterations")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="grid processes (1: this process)")
    p.add_argument("--output", type=Path, default=Path(__file__).parents[1] / "results",
                   help="stage cache and JSON results (default benchmarks/results, gitignored)")
    p.add_argument("--only", choices=SECTIONS, default=None,
                   help="run one section (random: GCL global against BC on random conditions; dataset: the "
                   "same on a robomimic-schema Lift file's random starts) and keep the others as docs/results.md "
                   "has them, each marked with the commit that generated it")
    p.add_argument("--manipulation-tasks", default=None, metavar="T,T,...",
                   help="the Manipulation section on these tasks only (its default: reach_visual,lift); the "
                   "section says which it ran")
    p.add_argument("--table1-seeds", default=None, metavar="S,S,...",
                   help="Table 1 on these seeds only (its default: 0-4); the header says so")
    p.add_argument("--table1-costs", default=None, metavar="C,C,...",
                   help="Table 1's vision task with these costs only (its default: nn,affine); the header says so")
    args = p.parse_args(argv)
    command = shlex.join([".venv/bin/python", SCRIPT, *(sys.argv[1:] if argv is None else argv)])
    root = args.output.absolute()
    root.mkdir(parents=True, exist_ok=True)
    started, load, revision = time.perf_counter(), os.getloadavg()[0], commit()
    date = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    fig2_parser, table1_parser, random_parser = argparse.ArgumentParser(), argparse.ArgumentParser(), argparse.ArgumentParser()
    paper_fig2.add_arguments(fig2_parser)
    paper_table1.add_arguments(table1_parser)
    bc_vs_global.add_arguments(random_parser)
    random_args = random_parser.parse_args(QUICK_RANDOM if args.quick else [])
    manipulation_parser = argparse.ArgumentParser()
    bc_vs_global.add_arguments(manipulation_parser)
    manipulation_args = manipulation_parser.parse_args(
        (QUICK_MANIPULATION if args.quick else MANIPULATION)
        + (["--tasks", args.manipulation_tasks] if args.manipulation_tasks else []))
    dataset_parser = argparse.ArgumentParser()
    dataset_random_starts.add_arguments(dataset_parser)
    dataset_args = dataset_parser.parse_args(QUICK_DATASET if args.quick else [])
    fig2_args = fig2_parser.parse_args(QUICK_FIG2 if args.quick else [])
    table1_args = table1_parser.parse_args((QUICK_TABLE1 if args.quick else [])
                                           + (["--seeds", args.table1_seeds] if args.table1_seeds else [])
                                           + (["--costs", args.table1_costs] if args.table1_costs else []))
    fig2 = table1 = random = dataset = manipulation = None
    if args.only in (None, "fig2"):
        fig2 = paper_fig2.collect(fig2_args, root, args.workers)
        paper_fig2.plot(fig2, root)
    if args.only in (None, "table1"):
        table1 = paper_table1.collect(table1_args, root, args.workers)
    if args.only in (None, "random"):
        random = bc_vs_global.collect(random_args, root, args.workers)
    if args.only in (None, "manipulation"):  # its own folder: bc_vs_global's cache keys do not hold the task list
        manipulation = bc_vs_global.collect(manipulation_args, root / "manipulation", args.workers)
    if args.only in (None, "dataset"):  # its own folder: the study's cache and its seeds' Lift files
        dataset = dataset_random_starts.collect(dataset_args, root / "dataset_random_starts", args.workers)
    seconds = time.perf_counter() - started
    for name, result in (("paper_fig2.json", fig2), ("paper_table1.json", table1), ("bc_vs_global.json", random),
                         ("manipulation.json", manipulation), ("dataset_random_starts.json", dataset)):
        if result is not None:
            write_json(root / name, {"command": command, "commit": revision, "date": date, **result})
    mode = ("**QUICK mode: a smoke test of the pipeline, not a reproduction.** Fig. 2: nav2d from demo init "
            "only, 2 seeds, 2 iterations; Table 1: reach_visual with the NN cost on one test condition, 2 seeds, "
            "1 iteration of 2 samples, a 3-epoch autoencoder, 1 scored rollout per condition; random conditions: "
            "nav2d, 2 seeds, 2 GCL iterations, 2 draws. The full run is "
            f"`.venv/bin/python {SCRIPT}`."
            if args.quick else "full: every benchmark with its defaults" if args.only is None else
            f"full protocol, **{TITLES[args.only]} only** (`--only {args.only}`); the other sections are kept "
            "from earlier generations of this file, each saying which")
    if args.manipulation_tasks and args.only in (None, "manipulation"):
        mode += (f"; **the Manipulation section on {args.manipulation_tasks} only** (`--manipulation-tasks`), "
                 f"of its default {MANIPULATION[1]}")
    if args.table1_seeds and args.only in (None, "table1"):
        mode += f"; **Table 1 on seeds {args.table1_seeds} only** (`--table1-seeds`), fewer than its default 5"
    header = [
        "# Results: paper Fig. 2 and Table 1, GCL global against BC on random conditions and on a Lift file",
        "",
        f"<!-- generated by {SCRIPT}: never edit by hand, rerun the command -->",
        "",
        f"- command: `{command}`",
        f"- commit: `{revision}`",
        f"- date: {date}",
        f"- machine: {os.cpu_count()} CPU cores ({platform.system()} {platform.machine()}, Python "
        f"{platform.python_version()}), no GPU used; load average {load:.1f} at the start; {args.workers} grid "
        f"worker(s); wall time {seconds:.0f} s",
        f"- mode: {mode}",
        "- cells: mean ± half-width of the 95 % Student-t confidence interval over the seeds (n = seeds; each "
        "seed is its own demos, q_0, cost initialisation and samples, and its value is the mean over the test "
        "conditions, or the random draws, and rollouts); an interval is not clipped to the metric's range",
        f"- mean build time per run (train + eval, stage manifests): "
        f"{run_costs(fig2, table1, random, dataset, manipulation)}",
        "",
    ]
    earlier = RESULTS_MD.read_text(encoding="utf-8") if args.only and RESULTS_MD.is_file() and not args.quick else None
    lines = body(fig2, table1, fig2_args, table1_args, random, dataset, dataset_args, earlier, manipulation)
    RESULTS_MD.parent.mkdir(parents=True, exist_ok=True)
    with replacing(RESULTS_MD) as tmp:
        tmp.write_text("\n".join(header + lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    print(f"\nwrote {RESULTS_MD} in {seconds:.0f} s", file=sys.stderr)
    if not args.quick:
        quoted = f"Quoted from `docs/results.md` (commit `{revision}`, {date}; `{command}`):"
        if write_readme_block(lines, quoted):
            print(f"refreshed the results block of {README}", file=sys.stderr)
        else:
            print(f"{README}: no {BEGIN} … {END} block; the README was left as it is", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
