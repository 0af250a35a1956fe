"""`setting`: a config field that carries its own help, so the CLI's flag is made from it.

core_model/cli/flags.py turns a dataclass of settings into argparse flags and the parsed
flags back into the dataclass: a new setting is one field, its flag and help come with it.
The metadata it reads, besides `help`:
  flag     the flag's name when it is not --field-name; None: no flag of its own (the field
           keeps its default, or the command sets it from an explicit flag such as --dtype)
  metavar  as argparse's
  choices  as argparse's
  parse    text -> value, for a field whose value is not its flag's text (a split's sizes, a
           task mix); applied when the config is built, so an absent flag keeps the default
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import MISSING, field
from typing import Any


def setting(default: Any = MISSING, help: str = "", *, factory: Callable[[], Any] | Any = MISSING,
            **flag: Any) -> Any:
    """A dataclass field with `default` (or `factory` for a mutable one) and its flag's help."""
    return field(default=default, default_factory=factory, metadata={"help": help, **flag})
