"""Command-line flags for every field of a (nested) config dataclass: `--agent.actor_lr 3e-4`."""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any

from flock_mj.config import dataclass_in


def _flags(cls: type, prefix: str = "") -> list[tuple[str, Any, Any]]:
    hints = typing.get_type_hints(cls)
    out: list[tuple[str, Any, Any]] = []
    for f in dataclasses.fields(cls):
        nested = dataclass_in(hints[f.name])
        if nested is not None:
            out += _flags(nested, f"{prefix}{f.name}.")
        else:
            default = f.default if f.default is not dataclasses.MISSING else None
            out.append((prefix + f.name, hints[f.name], default))
    return out


def _bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def add_config_flags(parser: argparse.ArgumentParser, cls: type) -> None:
    """Adds one optional flag per leaf field of `cls`; unset flags keep the config's default."""
    for name, hint, default in _flags(cls):
        kwargs: dict[str, Any] = {"default": argparse.SUPPRESS, "dest": "cfg:" + name,
                                  "help": f"default {default!r}"}
        origin = typing.get_origin(hint)
        if origin is tuple:
            args = typing.get_args(hint)
            variable = len(args) == 2 and args[1] is Ellipsis
            kwargs.update(nargs="*" if variable else len(args), type=args[0])
        elif hint is bool:
            kwargs["type"] = _bool
        elif hint in (int, float, str):
            kwargs["type"] = hint
        parser.add_argument("--" + name, **kwargs)


def config_values(args: argparse.Namespace) -> dict[str, Any]:
    """The nested mapping of the config flags that were given."""
    out: dict[str, Any] = {}
    for key, value in vars(args).items():
        if not key.startswith("cfg:"):
            continue
        *parents, leaf = key[4:].split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return out
