"""Turning config-file tables and command-line flags into a stage's settings dataclass."""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from gcl.errors import UserError
from gcl.perception.settings import parse_image_size

S = TypeVar("S")

def _accepts(hint: Any, kind: type) -> bool:
    if hint is kind or typing.get_origin(hint) is kind:
        return True
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return any(_accepts(arg, kind) for arg in typing.get_args(hint))
    return False


def _coerce(name: str, hint: Any, value: Any) -> Any:
    if value is None:
        return None
    if "image_size" in name:
        return parse_image_size(value)
    if _accepts(hint, Path) and isinstance(value, str):
        return Path(value).expanduser()
    if _accepts(hint, tuple) and isinstance(value, list):
        return tuple(value)
    if _accepts(hint, list) and isinstance(value, tuple):
        return list(value)
    if _accepts(hint, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def make_settings(cls: type[S], raw: Mapping[str, Any], where: str) -> S:
    """Build ``cls`` from ``raw``; an unknown key is a one-line error naming the known ones."""
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(raw) - names)
    if unknown:
        raise UserError(f"{where}: unknown setting(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
    hints = typing.get_type_hints(cls)
    values = {k: _coerce(k, hints.get(k), v) for k, v in raw.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where}: {exc}") from None


def settings_dict(settings: Any, exclude: tuple[str, ...] = ()) -> dict[str, Any]:
    """A settings dataclass as a JSON-able dict (paths as strings), without ``exclude``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(settings):
        if f.name in exclude:
            continue
        value = getattr(settings, f.name)
        out[f.name] = _plain(value)
    return out


def _plain(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return settings_dict(value)
    return value
