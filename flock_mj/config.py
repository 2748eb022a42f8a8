"""Helpers for frozen config dataclasses: strict construction from mappings and range checks."""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from flock_mj.errors import ConfigError

T = TypeVar("T")


def field_names(cls: type) -> list[str]:
    """Names of the fields of a config dataclass, in declaration order."""
    return [f.name for f in dataclasses.fields(cls)]


def from_mapping(cls: type[T], values: Mapping[str, Any] | T | None) -> T:
    """Builds config `cls` from a mapping, rejecting unknown keys.

    Nested config dataclasses may be given as mappings themselves.

    Raises:
        ConfigError: on an unknown key (the message lists the allowed ones) or a bad value.
    """
    if values is None:
        return cls()
    if isinstance(values, cls):
        return values
    if not isinstance(values, Mapping):
        raise ConfigError(f"{cls.__name__} expects a mapping or a {cls.__name__}, got {values!r}")
    allowed = field_names(cls)
    unknown = sorted(set(values) - set(allowed))
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} key(s) {unknown}; allowed: {allowed}")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        nested = dataclass_in(hints[name])
        if nested is not None and value is not None:
            value = from_mapping(nested, value)  # a mapping, an instance, or a ConfigError
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


def dataclass_in(hint: Any) -> type | None:
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return hint
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        for arg in typing.get_args(hint):
            if dataclasses.is_dataclass(arg) and isinstance(arg, type):
                return arg
    return None


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (possibly nested) config dataclass."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            value = to_dict(value)
        elif isinstance(value, tuple):
            value = list(value)
        out[f.name] = value
    return out


def changed_fields(config: Any, reference: Any) -> dict[str, Any]:
    """The nested dict of the fields where `config` differs from `reference` (same class)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        mine, theirs = getattr(config, f.name), getattr(reference, f.name)
        if dataclasses.is_dataclass(mine) and not isinstance(mine, type):
            sub = changed_fields(mine, theirs)
            if sub:
                out[f.name] = sub
        elif mine != theirs:
            out[f.name] = list(mine) if isinstance(mine, tuple) else mine
    return out


def check_range(
    owner: str,
    name: str,
    value: float,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """Raises ConfigError unless `low <= value <= high` (bounds optionally open) and finite."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = (value > low if low_open else value >= low) and (
            value < high if high_open else value <= high
        )
    if not ok:
        lo = "(" if low_open else "["
        hi = ")" if high_open else "]"
        raise ConfigError(
            f"{owner}.{name} = {value!r} is outside the allowed range {lo}{low}, {high}{hi}")


def check_choice(owner: str, name: str, value: Any, choices: tuple[Any, ...]) -> None:
    """Raises ConfigError unless `value` is one of `choices`."""
    if value not in choices:
        raise ConfigError(f"{owner}.{name} = {value!r}; allowed: {list(choices)}")


def check_int(owner: str, name: str, value: Any, low: int, high: int | None = None) -> None:
    """Raises ConfigError unless `value` is an int in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (
        high is not None and value > high
    ):
        top = "inf" if high is None else str(high)
        raise ConfigError(f"{owner}.{name} = {value!r} must be an integer in [{low}, {top}]")
