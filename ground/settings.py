"""Settings given as ``PATH=VALUE`` (``--set`` on every command) or as JSON values (the station
config), read against the frozen config dataclasses they belong to, by the fields' types.

A path is dotted through nested configs: ``nerf.model.sky_profile=8`` is the mission's
``nerf`` (a :class:`~flynerf.ground.nerf.config.TrainConfig`), its ``model``, its
``sky_profile``. A tuple field takes comma-separated numbers (``nerf.model.field.res_schedule=32,64,112``).
Changes are nested dicts (``{"nerf": {"model": {"sky_profile": 8}}}``), applied by :func:`replaced`;
:func:`flatten` and :func:`config_diff` give a config as dotted paths and the paths where two differ.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing

__all__ = ["SettingsError", "parse_sets", "check_values", "replaced", "flatten", "config_diff"]


class SettingsError(ValueError):
    """A setting that is not one, or a value its field cannot take; the message says which."""


def _args(t) -> tuple:
    return typing.get_args(t) if isinstance(t, types.UnionType) or typing.get_origin(t) is typing.Union else (t,)


def _kinds(cls) -> dict[str, tuple]:
    """Field name -> ("config", its class) for a nested config, or ("value", scalar type, tuple
    length or None, whether it is a tuple, whether None is allowed) for a field a setting can give."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        if dataclasses.is_dataclass(t):
            out[f.name] = ("config", t)
            continue
        args = _args(t)
        optional = type(None) in args
        scalars = [a for a in args if a in (bool, int, float, str)]
        tuples = [a for a in args if typing.get_origin(a) is tuple]
        if len(scalars) == 1 and not tuples:
            out[f.name] = ("value", scalars[0], None, False, optional)
        elif len(tuples) == 1 and not scalars:
            items = typing.get_args(tuples[0])
            n = None if len(items) == 2 and items[1] is Ellipsis else len(items)
            if items and items[0] in (int, float) and all(i in (items[0], Ellipsis) for i in items):
                out[f.name] = ("value", items[0], n, True, optional)
    return out


def _paths(cls, prefix: str = "") -> list[str]:
    out = []
    for name, kind in _kinds(cls).items():
        out += _paths(kind[1], f"{prefix}{name}.") if kind[0] == "config" else [prefix + name]
    return out


def _read(kind: type, text: str):
    if kind is bool:
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(text)
    return kind(text)


def _field(cls, path: str) -> tuple | None:
    """The value kind of dotted ``path`` in ``cls``, or None where it is no such setting."""
    *head, last = path.split(".")
    for name in head:
        kind = _kinds(cls).get(name)
        if kind is None or kind[0] != "config":
            return None
        cls = kind[1]
    kind = _kinds(cls).get(last)
    return kind if kind is not None and kind[0] == "value" else None


def _put(d: dict, path: str, value) -> None:
    *head, last = path.split(".")
    for name in head:
        d = d.setdefault(name, {})
    d[last] = value


def _unknown(item: str, key: str | None, classes) -> str:
    """What to say of an item that names no setting: the paths like it, else the settings there are."""
    paths = [p for c in classes for p in _paths(c)]
    if key is None:
        return f"--set takes PATH=VALUE (e.g. nerf.model.sky_profile=8), got {item!r}"
    last = key.rsplit(".", 1)[-1]
    like = [p for p in paths if p.rsplit(".", 1)[-1] == last] or difflib.get_close_matches(key, paths, 3, 0.8)
    if like:
        return f"--set {key}: no such setting; did you mean {' or '.join(like)}?"
    tops = list(dict.fromkeys(p.split(".")[0] + (".*" if "." in p else "") for p in paths))
    return f"--set {key}: no such setting; the settings are {', '.join(tops)}"


def parse_sets(items: list[str], *classes) -> list[dict]:
    """``PATH=VALUE`` items as one dict of nested changes per config class in ``classes`` (a
    path goes to the first class that has it; ``none`` turns an optional one off)."""
    out = [{} for _ in classes]
    for item in items:
        key, sep, value = item.partition("=")
        found = [(i, _field(c, key)) for i, c in enumerate(classes)] if sep else []
        k, kind = next(((i, kd) for i, kd in found if kd is not None), (None, None))
        if kind is None:
            raise SettingsError(_unknown(item, key if sep else None, classes))
        _, scalar, n, is_tuple, optional = kind
        if optional and value.lower() in ("none", "null"):
            _put(out[k], key, None)
            continue
        try:
            v = tuple(_read(scalar, x) for x in value.split(",")) if is_tuple else _read(scalar, value)
        except (TypeError, ValueError):
            what = f"comma-separated {scalar.__name__}s" if is_tuple else scalar.__name__
            raise SettingsError(f"--set {key}: cannot read {value!r} as {what}") from None
        if is_tuple and n is not None and len(v) != n:
            raise SettingsError(f"--set {key} takes {n} comma-separated numbers, got {value!r}")
        _put(out[k], key, v)
    return out


def _check(v, scalar: type, where: str):
    if scalar is float and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if not isinstance(v, scalar) or (scalar is int and isinstance(v, bool)):
        raise SettingsError(f"{where} must be {scalar.__name__}, got {v!r}")
    return v


def check_values(body: dict, cls, where: str, refuse: tuple[str, ...] = (), what: str = "setting") -> dict:
    """JSON ``body`` (nested objects for nested configs) checked against ``cls``'s fields (an int
    where a float goes is a float; a list where a tuple goes is a tuple); raises
    :class:`SettingsError` naming ``where``. ``refuse`` names fields that are not settings here."""
    kinds = _kinds(cls)
    out = {}
    for key, v in body.items():
        if key not in kinds or key in refuse:
            raise SettingsError(f"{where}.{key}: not a {what}")
        kind = kinds[key]
        if kind[0] == "config":
            if not isinstance(v, dict):
                raise SettingsError(f"{where}.{key} must be an object of {kind[1].__name__} settings, got {v!r}")
            out[key] = check_values(v, kind[1], f"{where}.{key}", what=what)
            continue
        _, scalar, n, is_tuple, optional = kind
        if v is None and optional:
            out[key] = None
        elif is_tuple:
            if not isinstance(v, (list, tuple)) or (n is not None and len(v) != n):
                raise SettingsError(f"{where}.{key} must be a list of {n or 'some'} numbers, got {v!r}")
            out[key] = tuple(_check(x, scalar, f"{where}.{key}[{i}]") for i, x in enumerate(v))
        else:
            out[key] = _check(v, scalar, f"{where}.{key}")
    return out


def replaced(cfg, changes: dict, at: str = ""):
    """``cfg`` with nested ``changes`` applied (a dict where a field is a config changes that
    config's fields); each changed config's own checks run as it is made, and a nested one's
    refusal names its path (``nerf.model.sky_profile must be ...``)."""
    kw = {}
    for key, v in changes.items():
        cur = getattr(cfg, key, None)
        kw[key] = replaced(cur, v, f"{at}{key}.") if dataclasses.is_dataclass(cur) and isinstance(v, dict) else v
    try:
        return dataclasses.replace(cfg, **kw)
    except SettingsError:
        raise
    except ValueError as e:
        if not at:
            raise
        raise SettingsError(f"{at}{e}") from None


def flatten(cfg, prefix: str = "") -> dict:
    """``cfg`` as ``{dotted path: value}``, through its nested configs."""
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            out.update(flatten(v, f"{prefix}{f.name}."))
        else:
            out[prefix + f.name] = list(v) if isinstance(v, tuple) else v
    return out


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        return a == b or (math.isnan(a) and math.isnan(float(b)))
    return a == b


def config_diff(a: dict, b: dict, skip: tuple[str, ...] = ()) -> list[tuple[str, object, object]]:
    """Where flattened configs ``a`` and ``b`` (:func:`flatten`) differ: (path, a's, b's), in
    ``a``'s order, paths in ``skip`` (or under one, ``"x."``) left out; a path one lacks is None there."""
    out = []
    for key in list(a) + [k for k in b if k not in a]:
        if key in skip or any(s.endswith(".") and key.startswith(s) for s in skip):
            continue
        va, vb = a.get(key), b.get(key)
        if not _same(va, vb):
            out.append((key, va, vb))
    return out
