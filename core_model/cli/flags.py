"""Flags made from a config dataclass of `setting`s (core_model/training/setting.py), and the
parsed flags made back into the config, so a new setting is one field: its flag and help come
with it. A command adds the flags that are not settings (paths, --config, --dtype...) itself.

A field's flag is --field-name (or its `flag`) with the field's default and `help`; a bool
field is a switch, off by default; `X | None` takes X. A field with `parse` takes text,
parsed when the config is built; one with `choices` takes one of them.
"""

from __future__ import annotations

import argparse
import types
import typing
from dataclasses import Field, fields
from pathlib import Path
from typing import Any, TypeVar

Config = TypeVar("Config")
TYPES = (int, float, str, Path)


def flag_of(field: Field) -> str | None:
    """The field's flag, None where it has none of its own."""
    return field.metadata.get("flag", "--" + field.name.replace("_", "-"))


def add_flags(parser: argparse.ArgumentParser, config: type) -> None:
    """One flag per field of the dataclass `config`, in field order."""
    hints = typing.get_type_hints(config)
    for field in fields(config):
        flag = flag_of(field)
        if flag is None:
            continue
        options = {"help": field.metadata["help"]}
        for key in ("metavar", "choices"):
            if key in field.metadata:
                options[key] = field.metadata[key]
        if "parse" in field.metadata:
            parser.add_argument(flag, default=None, **options)
        elif hints[field.name] is bool:
            if field.default is not False:
                raise TypeError(f"{config.__name__}.{field.name}: a switch is off by default")
            parser.add_argument(flag, action="store_true", **options)
        else:
            parser.add_argument(flag, type=flag_type(config, field.name, hints[field.name]),
                                default=field.default, **options)


def flag_type(config: type, name: str, hint: Any) -> type:
    """int, float, str or Path: the hint itself, or X of `X | None`."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        kinds = [a for a in typing.get_args(hint) if a is not type(None)]
        hint = kinds[0] if len(kinds) == 1 else hint
    if hint not in TYPES:
        raise TypeError(f"{config.__name__}.{name} ({hint}): give it `parse` or flag=None")
    return hint


def from_flags(config: type[Config], args: argparse.Namespace, **given: Any) -> Config:
    """The config the parsed flags ask for; `given` sets fields (those without a flag of their
    own); the other fields without one, and a `parse` field whose flag is absent, keep their
    defaults."""
    values = {}
    for field in fields(config):
        flag = flag_of(field)
        if field.name in given:
            values[field.name] = given[field.name]
        elif flag is not None:
            value = getattr(args, flag.lstrip("-").replace("-", "_"))
            if "parse" not in field.metadata:
                values[field.name] = value
            elif value is not None:
                values[field.name] = field.metadata["parse"](value)
    return config(**values)
