"""Typed YAML sections: dataclasses whose fields carry their unit, range and documentation.

`load(cls, data, path)` turns parsed YAML into `cls`, rejecting unknown keys, wrong types
and out-of-range values with a `ConfigError` that names the key path and the reason.
`reference(cls)` lists every key with type, unit, default and meaning: the README's config
reference is generated from it, so the documentation cannot drift from the loader.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterator
from dataclasses import MISSING
from pathlib import Path
from typing import Any, Literal, NamedTuple, TypeVar, get_args, get_origin, get_type_hints

import yaml

T = TypeVar("T")


class SetupError(Exception):
    """A file or setting that cannot be used; the message is one line for the user."""


class ConfigError(Exception):
    """A bad value in a configuration: `path` is the dotted key path, `reason` says why."""

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(f"{path}: {reason}" if path else reason)
        self.path = path
        self.reason = reason


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a file that cannot be read, is not UTF-8 text, is not YAML or is
    empty raises SetupError("PATH: reason") on one line."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise SetupError(f"{p}: cannot read the file ({e.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise SetupError(
            f"{p}: line {line}: not UTF-8 text (byte 0x{raw[e.start]:02x}); "
            "save the file as UTF-8"
        ) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(e, "problem", None) or "invalid YAML"
        raise SetupError(f"{p}: {where}not valid YAML ({problem})") from None
    if data is None:
        raise SetupError(f"{p}: the file is empty")
    return data


def spec(
    default: Any = MISSING,
    *,
    doc: str,
    unit: str = "",
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
) -> Any:
    """A dataclass field with documentation, unit and bounds (ge/gt/le/lt)."""
    meta = {"doc": doc, "unit": unit, "ge": ge, "gt": gt, "le": le, "lt": lt}
    if isinstance(default, list | dict):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=meta)
    if dataclasses.is_dataclass(default):
        return dataclasses.field(
            default_factory=lambda: dataclasses.replace(default), metadata=meta
        )
    return dataclasses.field(default=default, metadata=meta)


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return f"the number {value}"
    if isinstance(value, str):
        return f"the text {value!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    if value is None:
        return "nothing (null)"
    return type(value).__name__


def _num(v: float) -> str:
    """A bound or value as a person writes it: 999999999, not 1e+09."""
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:g}"


def _number(value: Any, path: str, meta: dict[str, Any], integer: bool) -> float | int:
    kind = "a whole number" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(path, f"expected {kind}, got {_describe(value)}")
    if integer and not float(value).is_integer():
        raise ConfigError(path, f"expected {kind}, got {value}")
    if not math.isfinite(value):
        raise ConfigError(path, f"expected a finite number, got {value}")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    for key, ok, words in (
        ("ge", lambda b: value >= b, "at least"),
        ("gt", lambda b: value > b, "greater than"),
        ("le", lambda b: value <= b, "at most"),
        ("lt", lambda b: value < b, "less than"),
    ):
        bound = meta.get(key)
        if bound is not None and not ok(bound):
            raise ConfigError(path, f"must be {words} {_num(bound)}{unit}, got {_num(value)}")
    return int(value) if integer else float(value)


def _convert(tp: Any, value: Any, path: str, meta: dict[str, Any]) -> Any:
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(options[0], value, path, meta)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            listed = ", ".join(repr(c) for c in choices)
            raise ConfigError(path, f"must be one of {listed}, got {_describe(value)}")
        return value
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list) or len(value) != len(args):
            raise ConfigError(
                path, f"expected a list of {len(args)} numbers, got {_describe(value)}"
            )
        return tuple(
            _convert(a, v, _join(path, i), meta)
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is list:
        (item,) = get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(path, f"expected a list, got {_describe(value)}")
        return [_convert(item, v, _join(path, i), meta) for i, v in enumerate(value)]
    if origin is dict:
        item = get_args(tp)[1]
        if not isinstance(value, dict):
            raise ConfigError(path, f"expected a mapping, got {_describe(value)}")
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ConfigError(path, f"keys must be text, got {_describe(k)}")
            out[k] = _convert(item, v, _join(path, k), meta)
        return out
    if dataclasses.is_dataclass(tp):
        return load(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {_describe(value)}")
        return value
    if tp is float or tp is int:
        return _number(value, path, meta, tp is int)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected text, got {_describe(value)}")
        return value
    raise TypeError(f"unsupported schema type {tp!r} at {path}")


def load(cls: type[T], data: Any, path: str = "") -> T:
    """Build dataclass `cls` from a YAML mapping; raises `ConfigError` on any bad key or value.

    After the fields are converted, a `check()` method on `cls`, if any, validates the
    combination; it raises `ConfigError` with a path relative to the section.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a mapping of keys, got {_describe(data)}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(_join(path, str(key)), f"unknown key (known keys: {known})")
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], _join(path, name), dict(f.metadata))
        elif f.default is MISSING and f.default_factory is MISSING:
            raise ConfigError(_join(path, name), "required key is missing")
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if check is not None:
        try:
            check()
        except ConfigError as e:
            raise ConfigError(_join(path, e.path) if e.path else path, e.reason) from None
    return obj


def dump(obj: Any) -> Any:
    """The plain YAML data (mappings, lists, scalars) of a value `load` made: its inverse."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: dump(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, list | tuple):
        return [dump(v) for v in obj]
    return obj


class RefRow(NamedTuple):
    """One documented key: dotted path, type, unit, default and meaning."""

    key: str
    type: str
    unit: str
    default: str
    doc: str


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return (
            " or ".join(_type_name(a) for a in get_args(tp) if a is not type(None)) + " (optional)"
        )
    if origin is Literal:
        return " \\| ".join(f"`{c}`" for c in get_args(tp))
    if origin is tuple:
        return "[" + ", ".join(_type_name(a) for a in get_args(tp)) + "]"
    if origin is list:
        return f"list of {_type_name(get_args(tp)[0])}"
    if origin is dict:
        return f"mapping of text to {_type_name(get_args(tp)[1])}"
    if dataclasses.is_dataclass(tp):
        return "mapping"
    return {float: "number", int: "integer", bool: "boolean", str: "text"}.get(tp, str(tp))


def _inner_dataclass(tp: Any) -> Any:
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return tp
    if origin in (list, typing.Union, types.UnionType):
        for a in get_args(tp):
            inner = _inner_dataclass(a)
            if inner is not None:
                return inner
    return None


def reference(cls: type, prefix: str = "") -> Iterator[RefRow]:
    """Every key `cls` accepts, depth first, as rows of the config reference."""
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        tp = hints[f.name]
        inner = _inner_dataclass(tp)
        key = _join(prefix, f.name)
        if f.default is not MISSING:
            default = "—" if f.default is None else f"`{f.default}`"
        elif f.default_factory is not MISSING and inner is None:
            default = f"`{f.default_factory()}`"
        elif f.default_factory is not MISSING:
            default = "see below"
        else:
            default = "required"
        yield RefRow(
            key, _type_name(tp), f.metadata.get("unit", ""), default, f.metadata.get("doc", "")
        )
        if inner is not None:
            listed = get_origin(tp) is list or any(get_origin(a) is list for a in get_args(tp))
            sub = f"{key}[]" if listed else key
            yield from reference(inner, sub)
