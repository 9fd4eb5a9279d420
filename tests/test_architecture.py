"""The import layering of the package and a light command line.

    gcl.cli → gcl.pipelines → {gcl.datasets, gcl.perception, gcl.ioc, gcl.policy, gcl.envs},
    gcl.ioc → gcl.policy, and every module may import the ground floor (the modules directly in gcl/).
    Ground-floor modules import only each other and third-party libraries.

Every import counts, also relative and function-local ones.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import gcl

ROOT = Path(gcl.__file__).parent
GROUND = "ground"
SUBPACKAGES = frozenset(p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file())
ALLOWED = {
    "cli": {"pipelines"},
    "pipelines": {"datasets", "perception", "ioc", "policy", "envs"},
    "ioc": {"policy"},
    "datasets": set(),
    "perception": set(),
    "policy": set(),
    "envs": set(),
}
HEAVY = ("torch", "lerobot", "robosuite", "mujoco")
COMMANDS = ([], ["ingest"], ["features"], ["train"], ["eval"], ["run"])


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> str:
    """The subpackage of a ``gcl...`` module name, or GROUND for gcl itself and gcl/*.py."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in SUBPACKAGES else GROUND


def _imported(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every gcl module that ``path`` imports."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            # ``from gcl import files`` imports the module gcl.files, ``from gcl import x`` gcl itself
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                is_module = (ROOT.parent / sub.replace(".", "/")).with_suffix(".py").is_file() or \
                    (ROOT.parent / sub.replace(".", "/") / "__init__.py").is_file()
                found.append((node.lineno, sub if is_module else module))
    return [(line, m) for line, m in found if m == "gcl" or m.startswith("gcl.")]


def test_imports_follow_the_layering() -> None:
    assert set(ALLOWED) >= SUBPACKAGES, "a new subpackage needs a place in the layering"
    violations = []
    for path in sorted(ROOT.rglob("*.py")):
        source = _layer(_module_name(path))
        for line, module in _imported(path):
            target = _layer(module)
            if target in (GROUND, source) or target in ALLOWED.get(source, set()):
                continue
            violations.append(f"{path.relative_to(ROOT.parent)}:{line}: {source} imports {module}")
    assert not violations, "\n".join(violations)


WRAPPER = """
import json, runpy, sys
sys.argv = ["gcl-pipeline", *sys.argv[1:]]
try:
    runpy.run_module("gcl.cli.main", run_name="__main__")
except SystemExit as exc:
    status = exc.code
else:
    status = 0
print(json.dumps({"status": status, "heavy": [m for m in %r if m in sys.modules]}))
""" % (HEAVY,)


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c) or "gcl-pipeline")
def test_help_imports_nothing_heavy(command: list[str]) -> None:
    done = subprocess.run([sys.executable, "-c", WRAPPER, *command, "--help"], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["status"] in (0, None), done.stderr
    assert result["heavy"] == [], f"gcl-pipeline {' '.join(command)} --help imports {', '.join(result['heavy'])}"
