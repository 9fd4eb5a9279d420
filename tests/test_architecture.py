"""The import layering of the package and a light command line.

    gcl.cli → gcl.pipelines → gcl.algorithms → {gcl.perception, gcl.ioc, gcl.policy, gcl.envs},
    gcl.pipelines → gcl.datasets (and the layers below gcl.algorithms), gcl.ioc → gcl.policy, and every
    module may import the ground floor (the modules directly in gcl/). Ground-floor modules import only
    each other and third-party libraries; gcl.algorithms (the learning loops, free of files) imports
    no ``gcl.files``. No two gcl modules import each other, directly or through others.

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
    "pipelines": {"algorithms", "datasets", "perception", "ioc", "policy", "envs"},
    "algorithms": {"perception", "ioc", "policy", "envs"},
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


FORBIDDEN = {"algorithms": ("gcl.files",)}  # module-level rules inside an allowed layering
LONGEST_FUNCTION = 80  # lines, decorators left out


def test_algorithms_touch_no_files() -> None:
    found = [f"{path.relative_to(ROOT.parent)}:{line}: imports {module}"
             for path in sorted(ROOT.rglob("*.py")) for line, module in _imported(path)
             for banned in FORBIDDEN.get(_layer(_module_name(path)), ()) if module == banned]
    assert not found, "\n".join(found)


def _import_graph() -> dict[str, set[str]]:
    """gcl module → the gcl modules it imports (a package's import counts as its __init__'s)."""
    modules = {_module_name(p) for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for path in ROOT.rglob("*.py"):
        name = _module_name(path)
        graph[name] = {m for _, m in _imported(path) if m in modules and m != name}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (the modules along it), or None (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for root in sorted(graph):
        if state.get(root):
            continue
        path, stack = [root], [iter(sorted(graph[root]))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph[nxt])))
    return None


def test_no_import_cycle() -> None:
    cycle = _cycle(_import_graph())
    assert cycle is None, "import cycle: " + " → ".join(cycle)


def test_the_cycle_check_finds_a_cycle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_function_is_longer_than_80_lines() -> None:
    long = []
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > LONGEST_FUNCTION:
                    long.append(f"{path.relative_to(ROOT.parent)}:{node.lineno}: {node.name}: {lines} lines")
    assert not long, "\n".join(long)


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
