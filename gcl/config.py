"""Settings as nested dataclasses: one default per setting, strict TOML tables, generated CLI flags.

A settings class is a dataclass whose fields are made with :func:`setting` (a leaf: default, help,
allowed values, bounds) or :func:`table` (a nested settings class, a TOML table such as
``[train.ioc]``). The same field description drives

- :func:`build`: a (nested) mapping from TOML or flags → the dataclass, with strict types (an int is
  an int, a bool a TOML boolean, a float finite), bounds and choices checked, and every error one
  line naming the dotted setting (``train.traj_opt.kl_step: must be > 0, got -1``);
- :func:`add_flags` / :func:`given_flags`: argparse options generated from the fields (``--kl-step``
  at the top, ``--traj-opt.kl-step`` for a nested one), their help showing the default;
- :func:`to_dict`: the resolved settings as a JSON-able nested dict (what a stage key hashes).

Each class validates in ``__post_init__`` by calling :func:`check`, so a settings object built
from Python is checked exactly as one built from a file.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import math
import re
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from gcl.errors import UserError
from gcl.files import jsonable

_META = "gcl"


class SettingError(UserError):
    """A bad value for one setting; :func:`build` prefixes the table path to ``name``."""

    def __init__(self, name: str, message: str) -> None:
        self.name, self.message = name, message
        super().__init__(f"{name}: {message}")

    def under(self, prefix: str) -> "SettingError":
        return SettingError(f"{prefix}.{self.name}" if prefix else self.name, self.message)


@dataclasses.dataclass(frozen=True)
class _Leaf:
    help: str
    choices: tuple[Any, ...] | None = None
    low: float | None = None  # inclusive lower bound
    above: float | None = None  # exclusive lower bound
    high: float | None = None  # inclusive upper bound
    parse: Callable[[Any], Any] | None = None  # TOML/flag value → the field's value (e.g. "64x64")
    flag: str | None = None  # flag name when not the field's own (e.g. "camera" for cameras)
    repeat: bool = False  # the flag may be given several times (a list)
    metavar: str | None = None


def setting(default: Any = dataclasses.MISSING, *, help: str, choices: Sequence[Any] | None = None,
            low: float | None = None, above: float | None = None, high: float | None = None,
            parse: Callable[[Any], Any] | None = None, flag: str | None = None, repeat: bool = False,
            metavar: str | None = None) -> Any:
    """A leaf setting: its one default, its help text and what values it accepts."""
    leaf = _Leaf(help, tuple(choices) if choices is not None else None, low, above, high, parse, flag, repeat,
                 metavar)
    if isinstance(default, (list, dict, set)):
        value = default
        return dataclasses.field(default_factory=lambda: type(value)(value), metadata={_META: leaf})
    return dataclasses.field(default=default, metadata={_META: leaf})


def table(cls: type, *, help: str) -> Any:
    """A nested settings class: a TOML table of its own (``[train.ioc]``), defaults from ``cls``."""
    return dataclasses.field(default_factory=cls, metadata={_META: help})


def _leaf(f: dataclasses.Field) -> _Leaf | None:
    meta = f.metadata.get(_META)
    return meta if isinstance(meta, _Leaf) else None


def _is_table(f: dataclasses.Field) -> bool:
    return isinstance(f.metadata.get(_META), str)


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _strip_optional(hint: Any) -> tuple[Any, bool]:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0], len(args) != len(typing.get_args(hint))
    return hint, False


def _type_name(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin in (list, tuple):
        args = typing.get_args(hint)
        inner = _type_name(args[0]) if args else "value"
        return f"a list of {inner}s"
    return {bool: "a boolean (true or false)", int: "an integer", float: "a number", str: "a string",
            Path: "a path"}.get(hint, getattr(hint, "__name__", str(hint)))


def _coerce(hint: Any, value: Any, name: str) -> Any:
    """``value`` as ``hint`` strictly: no bool for a number, no string for a bool, finite floats."""
    hint, optional = _strip_optional(hint)
    if value is None:
        if optional:
            return None
        raise SettingError(name, f"expected {_type_name(hint)}, got nothing")
    origin = typing.get_origin(hint)
    if hint is bool:
        if isinstance(value, bool):
            return value
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                raise SettingError(name, f"must be a finite number, got {value!r}")
            return float(value)
    elif hint is str:
        if isinstance(value, str):
            return value
    elif hint is Path:
        if isinstance(value, (str, Path)):
            return Path(value).expanduser()
    elif isinstance(hint, type) and issubclass(hint, enum.Enum):  # a registry's names (gcl.splits.Split)
        try:
            return hint(value)
        except ValueError:
            raise SettingError(name, f"{value!r} is not one of {', '.join(str(m.value) for m in hint)}") from None
    elif origin in (list, tuple) and isinstance(value, (list, tuple)):
        args = typing.get_args(hint)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise SettingError(name, f"expected {len(args)} values, got {len(value)}")
            items = [_coerce(a, v, name) for a, v in zip(args, value)]
        else:
            items = [_coerce(args[0], v, name) for v in value] if args else list(value)
        return tuple(items) if origin is tuple else items
    elif hint is Any:
        return value
    raise SettingError(name, f"expected {_type_name(hint)}, got {value!r}")


def check(settings: Any) -> None:
    """Coerce and check every leaf of ``settings`` in place (call from ``__post_init__``).

    Nested tables given as mappings become their settings class. Errors name the field; :func:`build`
    adds the table path.
    """
    hints = _hints(type(settings))
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        if _is_table(f):
            cls = _strip_optional(hints[f.name])[0]
            if isinstance(value, Mapping):
                try:
                    value = build(cls, value)
                except SettingError as exc:
                    raise exc.under(f.name) from None
            elif not isinstance(value, cls):
                raise SettingError(f.name, f"expected a table of {cls.__name__} settings, got {value!r}")
            object.__setattr__(settings, f.name, value)
            continue
        leaf = _leaf(f)
        if leaf is None:
            continue
        if leaf.parse is not None and value is not None:
            try:
                value = leaf.parse(value)
            except SettingError as exc:
                raise SettingError(f.name, exc.message) from None
            except (TypeError, ValueError) as exc:
                raise SettingError(f.name, str(exc)) from None
        value = _coerce(hints[f.name], value, f.name)
        _check_range(f.name, value, leaf)
        object.__setattr__(settings, f.name, value)


def _check_range(name: str, value: Any, leaf: _Leaf) -> None:
    if value is None:
        return
    items = value if isinstance(value, (list, tuple)) else [value]
    for item in items:
        if leaf.choices is not None and item not in leaf.choices:
            shown = item.value if isinstance(item, enum.Enum) else item
            raise SettingError(name, f"{shown!r} is not one of {', '.join(map(str, leaf.choices))}")
        if isinstance(item, (int, float)) and not isinstance(item, bool):
            if leaf.low is not None and item < leaf.low:
                raise SettingError(name, f"must be >= {leaf.low:g}, got {item}")
            if leaf.above is not None and not item > leaf.above:
                raise SettingError(name, f"must be > {leaf.above:g}, got {item}")
            if leaf.high is not None and item > leaf.high:
                raise SettingError(name, f"must be <= {leaf.high:g}, got {item}")


def build(cls: type, raw: Mapping[str, Any], where: str = "", moved: Mapping[str, str] | None = None) -> Any:
    """``cls`` from a (nested) mapping; unknown keys, bad types and values are one :class:`UserError`.

    ``where`` prefixes every setting name (``"train"`` → ``train.ioc.w_u``). ``moved`` maps an old
    dotted key to its new home, so a config written for an older layout fails naming where it went.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, value in raw.items():
        path = f"{where}.{key}" if where else key
        if key not in fields or (_is_table(fields[key]) and not isinstance(value, Mapping)):
            new = (moved or {}).get(path)
            if new is not None:
                raise UserError(f"{path}: this setting moved to {new}")
            if key not in fields:
                known = ", ".join(sorted(fields))
                raise UserError(f"{path}: unknown setting (known in {where or 'this table'}: {known})")
            raise UserError(f"{path}: expected a table [{path}], got {value!r}")
        if _is_table(fields[key]):
            cls_ = _strip_optional(_hints(cls)[key])[0]
            value = build(cls_, value, path, moved)
        values[key] = value
    try:
        return cls(**values)
    except SettingError as exc:
        raise exc.under(where) from None


MAX_IMAGE_SIDE = 4096


def parse_image_size(value: Any) -> tuple[int, int] | None:
    """``"HxW"`` or a pair → (h, w) with positive sides; None stays None."""
    if value is None:
        return None
    if isinstance(value, (tuple, list)):
        if len(value) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            raise SettingError("image_size", f"expected HxW or two integers, got {value!r}")
        h, w = int(value[0]), int(value[1])
    else:
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(value))
        if m is None:
            raise SettingError("image_size", f"expected HxW (e.g. 64x64), got {value!r}")
        h, w = int(m.group(1)), int(m.group(2))
    if h <= 0 or w <= 0:
        raise SettingError("image_size", f"sides must be positive, got {h}x{w}")
    if max(h, w) > MAX_IMAGE_SIDE:
        raise SettingError("image_size", f"{h}x{w}: sides above {MAX_IMAGE_SIDE} are refused (frames are held in memory)")
    return h, w


def to_dict(settings: Any) -> dict[str, Any]:
    """The settings as a JSON-able nested dict (tables as dicts, paths as strings, tuples as lists)."""
    return jsonable(settings)


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``, table by table (a key of ``over`` wins; tables merge)."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


# -- the command line ------------------------------------------------------------------------------
def _flag_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ",".join(_flag_text(v) for v in value) if value else "(none)"
    if isinstance(value, float):
        return f"{value:g}"
    return "(none)" if value is None else str(value)


def _list_parser(inner: Callable[[str], Any]) -> Callable[[str], list[Any]]:
    def parse(text: str) -> list[Any]:
        try:
            return [inner(item.strip()) for item in text.split(",") if item.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated values, got {text!r}") from None

    return parse


_METAVARS = {int: "N", float: "X", str: "TEXT", Path: "PATH"}


def _scalar_parser(hint: Any) -> Callable[[str], Any]:
    if hint is int:
        return int
    if hint is float:
        return float
    if hint is Path:
        return Path
    return str


def add_flags(parser: argparse.ArgumentParser, cls: type, prefix: str = "", table_name: str = "",
              skip: Sequence[str] = ()) -> None:
    """Add one option per leaf of ``cls`` (recursively): ``--name`` or ``--table.name``.

    Only the flags given end up in the namespace (``default=SUPPRESS``), under the dotted key, so
    :func:`given_flags` can lay them over a config file.
    """
    hints = _hints(cls)
    defaults = cls()
    group = parser.add_argument_group(f"[{table_name}] settings" if table_name else None) if prefix else parser
    nested = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        if _is_table(f):
            nested.append(f)
            continue
        leaf = _leaf(f)
        if leaf is None:
            continue
        hint, _ = _strip_optional(hints[f.name])
        dest = f"{prefix}{f.name}"
        flag = "--" + prefix.replace("_", "-") + (leaf.flag or f.name).replace("_", "-")
        default = getattr(defaults, f.name)
        help_text = leaf.help if default is None else f"{leaf.help} (default: {_flag_text(default)})"
        kw: dict[str, Any] = {"dest": dest, "default": argparse.SUPPRESS, "help": help_text}
        if hint is not bool and leaf.choices is None:
            kw["metavar"] = leaf.metavar or _METAVARS.get(hint, "X")
        if hint is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif leaf.repeat:
            kw.update(action="append", type=_scalar_parser(typing.get_args(hint)[0]))
        elif leaf.parse is not None:
            kw["type"] = str
        elif typing.get_origin(hint) in (list, tuple):
            kw["type"] = _list_parser(_scalar_parser(typing.get_args(hint)[0]))
            kw["metavar"] = leaf.metavar or "A,B,..."
        else:
            kw["type"] = _scalar_parser(hint)
            if leaf.choices is not None:
                kw["choices"] = list(leaf.choices)
        group.add_argument(flag, **kw)
    for f in nested:
        cls_ = _strip_optional(hints[f.name])[0]
        name = f"{table_name}.{f.name}" if table_name else f.name
        add_flags(parser, cls_, f"{prefix}{f.name}.", name)


def path_leaves(cls: type) -> list[tuple[str, ...]]:
    """The dotted names (as tuples) of the path-typed leaves of ``cls``, tables recursively."""
    hints = _hints(cls)
    out: list[tuple[str, ...]] = []
    for f in dataclasses.fields(cls):
        hint = _strip_optional(hints[f.name])[0]
        if _is_table(f):
            out += [(f.name, *rest) for rest in path_leaves(hint)]
        elif _leaf(f) is not None and hint is Path:
            out.append((f.name,))
    return out


def given_flags(namespace: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The flags of ``cls`` that were given, as a nested mapping ready for :func:`merge`."""
    out: dict[str, Any] = {}
    for dest, value in vars(namespace).items():
        parts = dest.split(".")
        if not _has_leaf(cls, parts):
            continue
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def _has_leaf(cls: type, parts: list[str]) -> bool:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    f = fields.get(parts[0])
    if f is None:
        return False
    if len(parts) == 1:
        return _leaf(f) is not None
    return _is_table(f) and _has_leaf(_strip_optional(_hints(cls)[parts[0]])[0], parts[1:])
