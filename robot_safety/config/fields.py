"""Config fields with their rules, and the checks that build a section from a TOML table.

:func:`setting` (``_f`` in the schema) makes a dataclass field carrying its documentation and
validation rule (bounds, allowed values, a length); :func:`build_section` builds a frozen
dataclass from a nested dict, rejecting unknown keys (with the nearest valid name), wrong types
and values outside the rules by their dotted key path.
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from dataclasses import field
from typing import Any

from robot_safety.errors import ConfigError, did_you_mean


def _f(default: Any, *, doc: str = "", gt: float | None = None, ge: float | None = None,
       le: float | None = None, lt: float | None = None,
       choices: tuple[Any, ...] | typing.Callable[[], tuple[Any, ...]] | None = None,
       length: int | None = None) -> Any:
    """A dataclass field carrying its validation rule (checked when a section is built).

    ``choices`` may be a function returning them (a registry's names, looked up when used).
    """
    meta = {"doc": doc, "gt": gt, "ge": ge, "le": le, "lt": lt, "choices": choices,
            "length": length}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)


#: The public name of :func:`_f`: how a section of a plant, filter or contact law of your own
#: declares its keys (``gain: float = setting(1.0, doc="...", gt=0.0)``).
setting = _f


def _shown(value: Any) -> str:
    """A value for a message: its repr, cut to a readable length (nested lists included)."""
    r = reprlib.Repr()
    r.maxlevel, r.maxlist, r.maxdict, r.maxstring, r.maxother = 3, 6, 6, 60, 60
    return r.repr(value)


def _shown_name(text: str) -> str:
    """A user's name or path for a message: in full up to 80 characters, else its two ends."""
    return text if len(text) <= 80 else f"{text[:40]}…{text[-30:]} ({len(text)} characters)"



def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def build_section(cls: type, data: Any, prefix: str, also: tuple[str, ...] = ()) -> Any:
    """Build dataclass ``cls`` from the table ``data`` whose keys sit under ``prefix``.

    Fields marked ``registered`` are not keys of the table (the caller fills them); ``also``
    are keys allowed beside the fields (named in the message for an unknown key).

    Raises:
        ConfigError: not a table, an unknown key, a wrong type or a value outside its
            rule; the message names the key path.
    """
    where = prefix.rstrip(".") or "<top level>"
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table, got {type(data).__name__} "
                          f"{_shown(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("registered")}
    for key in data:
        if key not in fields:
            allowed = [*fields, *also]
            raise ConfigError(
                f"unknown key '{_shown_name(prefix + str(key))}'"
                f"{did_you_mean(str(key), allowed, prefix)} (allowed here: {', '.join(allowed)})"
            )
    kwargs: dict[str, Any] = {}
    for name in fields:
        if name not in data:
            continue
        tp = hints[name]
        path = f"{prefix}{name}"
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            kwargs[name] = build_section(tp, data[name], path + ".")
        else:
            kwargs[name] = _coerce(data[name], tp, path)
    obj = cls(**kwargs)
    for name, fld in fields.items():  # noqa: B007 - fld used below
        if not dataclasses.is_dataclass(hints[name]):
            _validate(getattr(obj, name), fld.metadata, f"{prefix}{name}")
    return obj


def _coerce(value: Any, tp: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (list, typing.List):  # noqa: UP006
        (item_tp,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"{path}: expected a list of {_type_name(item_tp)}, got "
                              f"{_shown(value)}")
        return [_coerce(v, item_tp, f"{path}[{i}]") for i, v in enumerate(value)]
    if origin in (typing.Union, types.UnionType):
        raise ConfigError(f"{path}: unsupported type {tp}")  # not used by the schema
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {_shown(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {_shown(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {_shown(value)}")
        if not math.isfinite(value):
            raise ConfigError(f"{path}: expected a finite number, got {_shown(value)}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {_shown(value)}")
        return value
    raise ConfigError(f"{path}: unsupported type {tp}")


def _validate(value: Any, meta: Any, path: str) -> None:
    if not meta:
        return
    choices = meta.get("choices")
    if callable(choices):
        choices = choices()
    if choices is not None and value not in choices:
        extra = did_you_mean(str(value), map(str, choices))
        raise ConfigError(f"{path}: '{_shown_name(str(value))}' is not allowed{extra} (allowed: "
                          f"{', '.join(map(str, choices))})")
    length = meta.get("length")
    if length is not None and len(value) != length:
        raise ConfigError(f"{path}: expected {length} values, got {len(value)}: "
                          f"{_shown(value)}")
    items = value if isinstance(value, list) else [value]
    for v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        for op, bound, text in (("gt", meta.get("gt"), ">"), ("ge", meta.get("ge"), ">="),
                                ("lt", meta.get("lt"), "<"), ("le", meta.get("le"), "<=")):
            if bound is None:
                continue
            ok = {"gt": v > bound, "ge": v >= bound, "lt": v < bound, "le": v <= bound}[op]
            if not ok:
                doc = meta.get("doc")
                what = f" ({doc})" if doc else ""
                shown = str(v) if isinstance(v, int) else f"{v:.3g}"
                raise ConfigError(f"{path}{what}: got {shown}, must be {text} {bound}")
