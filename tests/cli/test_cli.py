"""The gcl-pipeline command: help, exit codes, config merging, one-line errors, environment."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gcl.cli.main import _settings, build_parser, main

COMMANDS = ("ingest", "features", "train", "eval", "run")


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcl.cli.main", *args], capture_output=True, text=True,
                          timeout=300, env=env)


def test_help_lists_the_five_subcommands() -> None:
    out = _cli("--help")
    assert out.returncode == 0
    for command in COMMANDS:
        assert command in out.stdout
    for command in COMMANDS:
        sub = _cli(command, "--help")
        assert sub.returncode == 0 and "--config" in sub.stdout and "--output" in sub.stdout


def test_unknown_subcommand_exits_2() -> None:
    out = _cli("frobnicate")
    assert out.returncode == 2
    assert "invalid choice" in out.stderr


def test_bad_input_is_one_line_exit_1(tmp_path: Path) -> None:
    out = _cli("features", str(tmp_path / "missing"), "--output", str(tmp_path / "f"))
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "missing" in lines[0] and "not found" in lines[0]
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "f").exists()


def test_verbose_shows_traceback(tmp_path: Path) -> None:
    out = _cli("eval", str(tmp_path / "nope"), "--output", str(tmp_path / "e"), "--verbose")
    assert out.returncode == 1 and "Traceback" in out.stderr


def test_bad_config_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("this is = = not toml")
    assert main(["run", "--config", str(bad), "--output", str(tmp_path / "o")]) == 1
    assert main(["run", "--config", str(tmp_path / "absent.toml"), "--output", str(tmp_path / "o")]) == 1


def test_run_config_with_unknown_table(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[ingest]\ngenerate='nav2d'\n[bogus]\nx=1\n")
    assert main(["run", "--config", str(cfg), "--output", str(tmp_path / "o")]) == 1
    assert "bogus" in capsys.readouterr().err


def test_flags_override_config(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("seed = 3\n[train]\ntask = 'nav2d'\niterations = 4\n[train.ioc]\nmethod = 'relent'\n"
                   "w_u = 0.2\n")
    args = build_parser().parse_args(["train", "--config", str(cfg), "--iterations", "7", "--output", "x"])
    settings = _settings(args)
    assert settings == {"task": "nav2d", "iterations": 7, "ioc": {"method": "relent", "w_u": 0.2}, "seed": 3}
    args = build_parser().parse_args(["train", "--config", str(cfg), "--seed", "9", "--output", "x"])
    assert _settings(args)["seed"] == 9
    # a nested flag overrides its key of the config's table and keeps the table's others
    args = build_parser().parse_args(["train", "--config", str(cfg), "--ioc.method", "gcl", "--output", "x"])
    assert _settings(args)["ioc"] == {"method": "gcl", "w_u": 0.2}
    # Flags that were not given do not clobber the config.
    args = build_parser().parse_args(["ingest", "--generate", "nav2d", "--camera", "a", "--camera", "b"])
    assert _settings(args) == {"generate": "nav2d", "cameras": ["a", "b"]}


def test_environment_defaults_respect_the_user() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "HF_HUB_OFFLINE")}
    code = "import os, gcl; print(os.environ['MUJOCO_GL'], os.environ['PYOPENGL_PLATFORM'], os.environ['HF_HUB_OFFLINE'])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == ["osmesa", "osmesa", "1"]
    env["MUJOCO_GL"] = "egl"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split()[0] == "egl"
