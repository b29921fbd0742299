"""Strict dataclass configs: build from a dict, refusing unknown keys (nanoGPT/timm style).

Why: a misspelt key in a config file or checkpoint must be an error, not silently ignored.
"""
from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

from cprpn.errors import ConfigError

T = TypeVar("T")


def strict_from_dict(cls: type[T], d: Any, what: str) -> T:
    """``cls(**d)`` for a dataclass ``cls``; ConfigError naming ``what`` for a non-dict, unknown
    keys (listing the known ones) or a bad value."""
    if not isinstance(d, dict):
        raise ConfigError(f"{what} must be a dict, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ConfigError(f"{what}: unknown keys {unknown}; known keys: {', '.join(sorted(names))}")
    try:
        return cls(**d)
    except TypeError as exc:
        raise ConfigError(f"{what}: {exc}") from exc
