"""The CP-RPN network: configs, construction, checkpoints and fast inference.

Names are re-exported lazily: ``import cprpn.models`` (and the torch-free
:mod:`cprpn.models.backends`) does not import torch; the first use of a name below does.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "default_weights_path": "checkpoint", "load_checkpoint": "checkpoint",
    "load_default_model": "checkpoint", "load_model": "checkpoint", "save_checkpoint": "checkpoint",
    "CONFIGS": "cprpn", "CPRPN": "cprpn", "ModelConfig": "cprpn", "build_model": "cprpn",
    "config_names": "cprpn", "resolve_config": "cprpn",
    "InferenceSession": "export",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
