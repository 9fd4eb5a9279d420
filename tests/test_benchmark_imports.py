"""Benchmark scripts run their stages as the CLI does: ``import gcl`` (its process defaults, such as
one OpenBLAS thread, which numpy reads when it loads) comes before numpy, scipy, torch or mujoco is
imported, directly or through the shared helpers. With OpenBLAS's own thread count the same run
differs from the CLI's in the last digits of its linear algebra, and GCL's iterations carry such a
difference into another result."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NUMERIC = {"numpy", "scipy", "torch", "mujoco", "robosuite", "pandas", "matplotlib"}


def _first_numeric_import(path: Path) -> tuple[int, str] | None:
    """(line, module) of the first top-level import that loads a numeric library before gcl, or
    None when gcl (or a shared helper that imports it first) comes first."""
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
        for name in names:
            top = name.split(".")[0]
            if top == "gcl" or name.startswith("benchmarks.common"):
                return None
            if top in NUMERIC or top == "benchmarks":
                return node.lineno, name
    return None


def test_benchmark_scripts_import_gcl_before_numerics() -> None:
    scripts = [p for group in ("common", "paper", "studies") for p in sorted((ROOT / "benchmarks" / group).glob("*.py"))]
    assert scripts
    late = {str(p.relative_to(ROOT)): hit for p in scripts if (hit := _first_numeric_import(p)) is not None}
    assert not late, f"import gcl first (before numpy): {late}"
