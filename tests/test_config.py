"""gcl.config: strict nested settings, one default per field, generated flags; the stage settings'
layout (task defaults as data, moved keys named)."""

from __future__ import annotations

import argparse
import dataclasses
import tomllib
from pathlib import Path

import pytest

from gcl import config
from gcl.config import SettingError, check, parse_image_size, setting, table
from gcl.envs import TASKS
from gcl.errors import UserError
from gcl.algorithms.settings import TrainSettings
from gcl.pipelines.config import MOVED, STAGE_SETTINGS, TASK_DEFAULTS_DIR, stage_settings, task_defaults


@dataclasses.dataclass(frozen=True)
class Inner:
    rate: float = setting(1.0, above=0, help="a rate")
    size: tuple[int, int] = setting((2, 3), low=1, help="a pair")
    on: bool = setting(True, help="a switch")

    def __post_init__(self) -> None:
        check(self)


@dataclasses.dataclass(frozen=True)
class Outer:
    count: int = setting(3, low=1, high=10, help="a count")
    kind: str = setting("a", choices=("a", "b"), help="a choice")
    names: list[str] | None = setting(None, help="names")
    path: Path | None = setting(None, help="a path")
    inner: Inner = table(Inner, help="the inner table")

    def __post_init__(self) -> None:
        check(self)


def test_build_nested_and_round_trip() -> None:
    built = config.build(Outer, {"count": 4, "path": "~/x", "inner": {"rate": 2, "size": [5, 6]}}, "outer")
    assert built == Outer(count=4, path=Path("~/x").expanduser(), inner=Inner(rate=2.0, size=(5, 6)))
    assert isinstance(built.inner.rate, float)
    assert config.to_dict(built) == {"count": 4, "kind": "a", "names": None, "path": str(Path("~/x").expanduser()),
                                     "inner": {"rate": 2.0, "size": [5, 6], "on": True}}
    assert config.build(Outer, config.to_dict(built)) == built


@pytest.mark.parametrize("raw, message", [
    ({"count": 2.5}, r"^outer\.count: expected an integer, got 2\.5$"),
    ({"count": True}, r"^outer\.count: expected an integer, got True$"),
    ({"count": 0}, r"^outer\.count: must be >= 1, got 0$"),
    ({"count": 11}, r"^outer\.count: must be <= 10, got 11$"),
    ({"kind": "c"}, r"^outer\.kind: 'c' is not one of a, b$"),
    ({"inner": {"on": "false"}}, r"^outer\.inner\.on: expected a boolean \(true or false\), got 'false'$"),
    ({"inner": {"rate": float("nan")}}, r"^outer\.inner\.rate: must be a finite number, got nan$"),
    ({"inner": {"rate": 0}}, r"^outer\.inner\.rate: must be > 0, got 0\.0$"),
    ({"inner": {"size": [1, 2, 3]}}, r"^outer\.inner\.size: expected 2 values, got 3$"),
    ({"inner": 3}, r"^outer\.inner: expected a table \[outer\.inner\], got 3$"),
    ({"bogus": 1}, r"^outer\.bogus: unknown setting \(known in outer: count, inner, kind, names, path\)$"),
    ({"inner": {"bogus": 1}}, r"^outer\.inner\.bogus: unknown setting"),
])
def test_bad_values_are_one_line_naming_the_setting(raw, message) -> None:
    with pytest.raises(UserError, match=message):
        config.build(Outer, raw, "outer")


def test_python_construction_is_checked_too() -> None:
    with pytest.raises(SettingError, match=r"^count: must be >= 1, got 0$"):
        Outer(count=0)
    with pytest.raises(SettingError, match=r"^inner\.rate: expected a number"):
        Outer(inner={"rate": "x"})  # a mapping for a table is built and checked
    assert Outer(inner={"rate": 3}).inner.rate == 3.0


def test_moved_keys_name_their_new_home() -> None:
    with pytest.raises(UserError, match=r"^train\.kl_step: this setting moved to \[train\.traj_opt\] kl_step$"):
        stage_settings("train", {"kl_step": 0.3})
    with pytest.raises(UserError, match=r"^train\.init: this setting moved to \[train\.init\] source$"):
        stage_settings("train", {"init": "random"})
    with pytest.raises(UserError, match=r"^features\.points: this setting moved to \[features\.autoencoder\] points$"):
        stage_settings("features", {"points": 8})
    for old, new in MOVED.items():
        assert new.startswith("[" + old.split(".")[0])


def test_parse_image_size() -> None:
    assert parse_image_size("64x48") == (64, 48)
    assert parse_image_size([32, 16]) == (32, 16)
    assert parse_image_size(None) is None
    for bad in ("64by64", [0, 4], [True, 4], "48", "100000x100000"):
        with pytest.raises(SettingError, match="image_size"):
            parse_image_size(bad)


def test_flags_are_generated_from_the_fields() -> None:
    parser = argparse.ArgumentParser()
    config.add_flags(parser, Outer, table_name="outer")
    args = parser.parse_args(["--count", "5", "--inner.rate", "0.5", "--no-inner.on", "--inner.size", "7,8"])
    given = config.given_flags(args, Outer)
    assert given == {"count": 5, "inner": {"rate": 0.5, "on": False, "size": [7, 8]}}
    merged = config.merge({"kind": "b", "inner": {"rate": 9.0}}, given)
    assert config.build(Outer, merged) == Outer(count=5, kind="b", inner=Inner(rate=0.5, size=(7, 8), on=False))
    assert config.given_flags(parser.parse_args([]), Outer) == {}
    text = parser.format_help()
    assert "--inner.rate X" in text and "(default: 1)" in text and "[outer.inner] settings" in text


def test_every_stage_default_builds_and_task_files_only_name_known_settings() -> None:
    for stage, cls in STAGE_SETTINGS.items():
        assert config.build(cls, {}, stage) == cls()
    files = sorted(TASK_DEFAULTS_DIR.glob("*.toml"))
    assert files, "per-task learner defaults live in gcl/configs/tasks"
    for path in files:
        with open(path, "rb") as fh:
            assert set(tomllib.load(fh)) == {"train"}
        builtin = path.stem in TASKS
        resolved = stage_settings("train", {"task": path.stem} if builtin else {}, None if builtin else path.stem)
        assert resolved != TrainSettings(task=path.stem if builtin else None)  # each file changes something


def test_task_defaults_sit_under_the_users_values() -> None:
    peg = stage_settings("train", {"task": "peg7"})
    assert (peg.ioc.lcr_weight, peg.ioc.mono_weight, peg.ioc.mono_margin) == (0.0, 100.0, -1.0)
    assert peg.cost_inputs == ("tip_dx", "tip_dy", "tip_dz", "top_dx", "top_dy", "top_dz")
    assert peg.ioc.w_u == TrainSettings().ioc.w_u  # not in the file: the field's default
    mine = stage_settings("train", {"task": "peg7", "ioc": {"lcr_weight": 0.5}})
    assert mine.ioc.lcr_weight == 0.5 and mine.ioc.mono_weight == 100.0
    assert stage_settings("train", {"task": "nav2d"}).ioc.w_u == task_defaults("nav2d")["ioc"]["w_u"] == 0.05
    assert stage_settings("train", {"task": "lift"}).init.variance == 0.01
    assert stage_settings("train", {}) == TrainSettings()  # no task yet: the demos name it (pipelines.stages)


def test_no_default_is_written_twice_between_train_and_its_components() -> None:
    """The stage's top-level fields and its tables' fields never share a name (no copies)."""
    top = {f.name for f in dataclasses.fields(TrainSettings)}
    for f in dataclasses.fields(TrainSettings):
        if dataclasses.is_dataclass(f.type) or f.name in ("init", "ioc", "traj_opt", "dynamics_prior"):
            nested = {g.name for g in dataclasses.fields(getattr(TrainSettings(), f.name))}
            assert not (nested & (top - {f.name})), (f.name, nested & top)
