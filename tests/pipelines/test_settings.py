from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from gcl.errors import UserError
from gcl.pipelines.settings import make_settings, parse_image_size, settings_dict


@dataclass(frozen=True)
class Example:
    image_size: tuple[int, int] = (84, 84)
    encoder: Path | None = None
    rate: float = 1.0
    cameras: tuple[str, ...] = ()


def test_parse_image_size() -> None:
    assert parse_image_size("64x48") == (64, 48)
    assert parse_image_size([32, 16]) == (32, 16)
    assert parse_image_size(None) is None
    with pytest.raises(UserError, match="expected HxW"):
        parse_image_size("64by64")


def test_make_settings_coerces_and_rejects_unknown_keys() -> None:
    s = make_settings(Example, {"image_size": "32x32", "encoder": "~/enc", "rate": 2, "cameras": ["a"]}, "x")
    assert s == Example((32, 32), Path("~/enc").expanduser(), 2.0, ("a",))
    assert settings_dict(s, exclude=("encoder",)) == {"image_size": [32, 32], "rate": 2.0, "cameras": ["a"]}
    with pytest.raises(UserError, match="unknown setting.*bogus.*known: cameras, encoder"):
        make_settings(Example, {"bogus": 1}, "x")
