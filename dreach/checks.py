"""Argument checks of the public Python API: each bad value a one-line DreachError naming the
argument and what is allowed (the CLI's and the spec's checks live with them)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .exceptions import DreachError


def shown(value) -> str:
    """A value as a one-line message shows it: a short repr of a scalar, else its type's name."""
    if value is None or isinstance(value, (str, bytes, bool, int, float, np.integer, np.floating)):
        text = repr(value)
        return text if len(text) <= 40 else text[:37] + "..."
    return type(value).__name__


def integer(value, name: str, lo: int, hi: int, error: type[DreachError] = DreachError) -> int:
    """``value`` as an int in [lo, hi] (a bool is no integer here)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not lo <= value <= hi:
        raise error(f"{name}: {shown(value)}; allowed: an integer in {lo}-{hi}")
    return int(value)


def choice(value, name: str, allowed: Sequence, error: type[DreachError] = DreachError):
    """``value`` if it is one of ``allowed`` (strings, or None)."""
    if not (value is None or isinstance(value, str)) or value not in allowed:
        raise error(f"{name}: {shown(value)}; allowed: {', '.join(map(str, allowed))}")
    return value


def path(value, name: str, error: type[DreachError] = DreachError) -> Path:
    """``value`` as a Path (a non-empty str or os.PathLike)."""
    if not isinstance(value, (str, os.PathLike)) or str(value) == "" or "\x00" in str(value):
        raise error(f"{name}: {shown(value)}; allowed: a file path")
    return Path(value)
