"""Text for the recordings' markdown documents."""

from __future__ import annotations

import re


def md(text: str) -> str:
    """Text shown literally in markdown."""
    return re.sub(r"([\\`*_{}\[\]<>()#+\-.!|~])", r"\\\1", str(text))
