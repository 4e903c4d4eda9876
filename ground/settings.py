"""Settings given as ``FIELD=VALUE`` (``--set`` on every command) or as JSON values (the station
config), read against the frozen config dataclasses they belong to, by the fields' types."""

from __future__ import annotations

import dataclasses
import types
import typing

__all__ = ["SettingsError", "parse_sets", "check_values"]


class SettingsError(ValueError):
    """A setting that is not one, or a value its field cannot take; the message says which."""


def _kinds(cls) -> dict[str, tuple[type, bool]]:
    """Field name -> (its scalar type, whether None is allowed), for the fields a setting can give."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        args = typing.get_args(t) if isinstance(t, types.UnionType) or typing.get_origin(t) is typing.Union else (t,)
        scalars = [a for a in args if a in (bool, int, float, str)]
        if len(scalars) == 1:
            out[f.name] = (scalars[0], type(None) in args)
    return out


def _read(kind: type, text: str):
    if kind is bool:
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(text)
    return kind(text)


def parse_sets(items: list[str], *classes) -> list[dict]:
    """``FIELD=VALUE`` items as one dict of typed values per config class in ``classes`` (a
    field goes to the first class that has it; ``none`` turns an optional one off)."""
    kinds = [_kinds(c) for c in classes]
    names = [f.name for c in classes for f in dataclasses.fields(c)]
    out = [{} for _ in classes]
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in names:
            raise SettingsError(f"--set takes FIELD=VALUE with FIELD one of {', '.join(names)}, got {item!r}")
        k = next((i for i, kd in enumerate(kinds) if key in kd), None)
        if k is None:
            raise SettingsError(f"--set {key} is not a setting --set can give")
        kind, optional = kinds[k][key]
        if optional and value.lower() in ("none", "null"):
            out[k][key] = None
            continue
        try:
            out[k][key] = _read(kind, value)
        except (TypeError, ValueError):
            raise SettingsError(f"--set {key}: cannot read {value!r} as {kind.__name__}") from None
    return out


def check_values(body: dict, cls, where: str, refuse: tuple[str, ...] = (), what: str = "setting") -> dict:
    """JSON ``body`` checked against ``cls``'s fields (an int where a float goes is a float;
    a list where a tuple goes is a tuple); raises :class:`SettingsError` naming ``where``."""
    hints = typing.get_type_hints(cls)
    kinds = _kinds(cls)
    out = {}
    for key, v in body.items():
        if key not in hints or key in refuse:
            raise SettingsError(f"{where}.{key}: not a {what}")
        if key in kinds:
            kind, optional = kinds[key]
            if v is None and optional:
                out[key] = None
                continue
            if kind is float and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)
            if not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
                raise SettingsError(f"{where}.{key} must be {kind.__name__}, got {v!r}")
            out[key] = v
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out
