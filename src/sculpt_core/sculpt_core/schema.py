"""Typed configuration from YAML mappings, validated once: the one mechanism behind every
config file of the project (cell, calibration target, policies, training) and every node's
parameters.

A config section is a dataclass whose field annotations name their parser (``float``, ``int``,
``bool``, ``str``, ``Vec3``, ``Range``, ``FloatList``, another config dataclass, ...).
``build(cls, mapping, key, error)`` makes one: unknown keys, missing required keys and values
of the wrong type or out of range are errors of the caller's type that name the key
(``cell.yaml: workspace.max_speed: must be > 0, got -1.0``). A field's ``setting(...)``
metadata carries its description, unit, choices and bounds; a section may add a
``check(key)`` method for rules across fields.
"""
from __future__ import annotations

import math
import re
import sys
from dataclasses import MISSING, field, fields, is_dataclass
from typing import Any


class ConfigError(ValueError):
    """A config is malformed; the message names the file and the key. Each config has its
    own subclass (CellConfigError, PolicyConfigError, ...)."""


# Annotation names that only select a parser (the dataclasses store tuples / lists).
Vec2 = Vec3 = Range = RGB = OptFloat = OptVec3 = ColourRanges = Numbers = tuple
FloatList = IntList = StrList = list


def setting(default: Any = MISSING, *, description: str = "", unit: str = "",
            choices: tuple | None = None, minimum: float | None = None,
            maximum: float | None = None, above: float | None = None,
            default_factory: Any = MISSING, dynamic: bool = False):
    """A dataclass field with what documents and bounds it: ``minimum``/``maximum`` inclusive,
    ``above`` exclusive (> above), ``choices`` the allowed values; ``dynamic``: a node
    parameter that takes any type (parsed from its string form)."""
    metadata = {"description": description, "unit": unit, "choices": choices,
                "minimum": minimum, "maximum": maximum, "above": above, "dynamic": dynamic}
    if default_factory is not MISSING:
        return field(default_factory=default_factory, metadata=metadata)
    return field(default=default, metadata=metadata)


# --- value parsers, keyed by annotation name ----------------------------------------------
def parse_number(v, key):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{key}: expected a number, got {v!r}")
    if not math.isfinite(v):
        raise ConfigError(f"{key}: must be finite, got {v!r}")
    return float(v)


def parse_vector(n):
    def parse(v, key):
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise ConfigError(f"{key}: expected a list of {n} numbers, got {v!r}")
        return tuple(parse_number(x, f"{key}[{i}]") for i, x in enumerate(v))
    return parse


def parse_numbers(v, key):
    """A non-empty list of numbers of any length."""
    if not isinstance(v, (list, tuple)) or not v:
        raise ConfigError(f"{key}: expected a non-empty list of numbers, got {v!r}")
    return tuple(parse_number(x, f"{key}[{i}]") for i, x in enumerate(v))


def parse_range(v, key):
    lo, hi = parse_vector(2)(v, key)
    if lo > hi:
        raise ConfigError(f"{key}: [min, max] with min <= max, got {list(v)}")
    return lo, hi


def parse_int(v, key):
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(f"{key}: expected an integer, got {v!r}")
    return int(v)


def parse_bool(v, key):
    if not isinstance(v, bool):
        raise ConfigError(f"{key}: expected true or false, got {v!r}")
    return v


def parse_str(v, key):
    if not isinstance(v, str) or not v:
        raise ConfigError(f"{key}: expected a non-empty string, got {v!r}")
    return v


def parse_text(v, key):
    """Any string, the empty one included."""
    if not isinstance(v, str):
        raise ConfigError(f"{key}: expected a string, got {v!r}")
    return v


def parse_rgb(v, key):
    rgb = parse_vector(3)(v, key)
    if any(not 0 <= c <= 255 for c in rgb):
        raise ConfigError(f"{key}: colour channels in [0, 255], got {list(v)}")
    return tuple(int(c) for c in rgb)


def parse_list(item):
    def parse(v, key):
        if not isinstance(v, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {v!r}")
        return [item(x, f"{key}[{i}]") for i, x in enumerate(v)]
    return parse


def parse_colour_ranges(v, key):
    if not isinstance(v, dict):
        raise ConfigError(f"{key}: expected a mapping channel -> [min, max], got {v!r}")
    out = {}
    for name, bounds in v.items():
        if not isinstance(bounds, (list, tuple)) or len(bounds) != 2:
            raise ConfigError(f"{key}.{name}: expected [min, max] (null = unbounded)")
        lo, hi = (None if b is None else parse_number(b, f"{key}.{name}") for b in bounds)
        if lo is not None and hi is not None and lo > hi and name != "h":   # hue may wrap
            raise ConfigError(f"{key}.{name}: [min, max] with min <= max, got {list(bounds)}")
        out[str(name)] = (lo, hi)
    return out


def _optional(parse):
    return lambda v, key: None if v is None else parse(v, key)


PARSERS = {"float": parse_number, "int": parse_int, "bool": parse_bool, "str": parse_str,
           "Text": parse_text, "Vec2": parse_vector(2), "Vec3": parse_vector(3),
           "Range": parse_range, "RGB": parse_rgb, "OptFloat": _optional(parse_number),
           "OptVec3": _optional(parse_vector(3)), "ColourRanges": parse_colour_ranges,
           "Numbers": parse_numbers, "FloatList": parse_list(parse_number),
           "IntList": parse_list(parse_int), "StrList": parse_list(parse_text)}
Text = str


def _section_class(cls, annotation: str):
    """The config dataclass an annotation names, looked up where ``cls`` or a base class of
    it (which may have declared the field) is defined."""
    for owner in cls.__mro__:
        module = sys.modules.get(owner.__module__)
        target = getattr(module, annotation, None)
        if isinstance(target, type) and is_dataclass(target):
            return target
    return None


def _check_bounds(value, f, key):
    meta = f.metadata
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{key}: must be one of {', '.join(map(str, choices))}, "
                          f"got {value!r}")
    values = value if isinstance(value, (list, tuple)) else [value]
    for v in values:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if meta.get("above") is not None and not v > meta["above"]:
            raise ConfigError(f"{key}: must be > {meta['above']:g}, got {value!r}")
        if meta.get("minimum") is not None and v < meta["minimum"]:
            raise ConfigError(f"{key}: must be >= {meta['minimum']:g}, got {value!r}")
        if meta.get("maximum") is not None and v > meta["maximum"]:
            raise ConfigError(f"{key}: must be <= {meta['maximum']:g}, got {value!r}")


def parse(kind: str, value, key: str, error: type[ConfigError] = ConfigError):
    """One value by its annotation name (``"Vec3"``, ``"str"``, ...), errors as ``error``."""
    try:
        return PARSERS[kind](value, key)
    except ConfigError as exc:
        if isinstance(exc, error):
            raise
        raise error(str(exc)) from None


def _sections_of(cls, annotation: str):
    """The section class of a ``tuple[Section, ...]`` annotation, else None."""
    match = re.fullmatch(r"tuple\[(\w+), \.\.\.\]", annotation)
    return _section_class(cls, match.group(1)) if match else None


def parse_field(cls, f, value, key, error=ConfigError):
    """One field's value: parsed by its annotation, bounds checked."""
    if not isinstance(f.type, str):
        raise TypeError(f"{cls.__name__}.{f.name}: a config dataclass needs its annotations as "
                        "names (from __future__ import annotations in its module)")
    section = _section_class(cls, f.type)
    if section is not None:
        return build(section, value, key, error)
    section = _sections_of(cls, f.type)
    if section is not None:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        return tuple(build(section, v, f"{key}[{i}]", error) for i, v in enumerate(value))
    parser = PARSERS.get(f.type)
    if parser is None:
        raise TypeError(f"{cls.__name__}.{f.name}: no parser for annotation {f.type!r}")
    parsed = parser(value, key)
    _check_bounds(parsed, f, key)
    return parsed


def build(cls, data, key: str, error: type[ConfigError] = ConfigError):
    """cls from a mapping: every key known, every value parsed by its annotation, missing
    ones take the default (or are an error when the field has none); then ``cls.check(key)``
    when it has one. Errors are raised as ``error``; ``key`` "" names the top level (keys
    without a prefix)."""
    def sub(name):
        return f"{key}.{name}" if key else name
    try:
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{key or 'top level'}: expected a mapping, got {data!r}")
        known = {f.name: f for f in fields(cls) if f.init}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ConfigError(f"{sub(unknown[0])}: unknown key (known: {', '.join(known)})")
        kwargs = {}
        for name, f in known.items():
            if name in data:
                kwargs[name] = parse_field(cls, f, data[name], sub(name), error)
            elif f.default is MISSING and f.default_factory is MISSING:
                raise ConfigError(f"{sub(name)}: missing")
        obj = cls(**kwargs)
        check = getattr(obj, "check", None)
        if check is not None:
            check(key)
        return obj
    except ConfigError as exc:
        if isinstance(exc, error):
            raise
        raise error(str(exc)) from None


def to_dict(obj) -> dict:
    """A config dataclass as the plain mapping build() reads (tuples as lists)."""
    def plain(v):
        if is_dataclass(v):
            return to_dict(v)
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    return {f.name: plain(getattr(obj, f.name)) for f in fields(obj) if f.init}


def describe(cls, prefix: str = "") -> list[dict]:
    """Every field of a config dataclass (nested sections flattened with dots): name, type,
    default, description, unit, choices and bounds; what documents a config or a node."""
    out = []
    for f in fields(cls):
        if not f.init:
            continue
        section = _section_class(cls, f.type) if isinstance(f.type, str) else None
        if section is not None:
            out += describe(section, f"{prefix}{f.name}.")
            continue
        default = f.default if f.default is not MISSING else (
            f.default_factory() if f.default_factory is not MISSING else None)
        out.append({"name": prefix + f.name, "type": f.type, "default": default,
                    **{k: v for k, v in f.metadata.items()}})
    return out


__all__ = ["ConfigError", "setting", "build", "parse", "parse_field", "to_dict", "describe", "PARSERS",
           "Vec2", "Vec3", "Range", "RGB", "OptFloat", "OptVec3", "ColourRanges", "Numbers",
           "FloatList", "IntList", "StrList", "Text"]
