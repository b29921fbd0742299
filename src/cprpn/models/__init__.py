"""The CP-RPN network: configs, construction, checkpoints and fast inference.

Names are re-exported lazily: ``import cprpn.models`` (and the torch-free
:mod:`cprpn.models.backends`) does not import torch; the first use of a name below does.
"""
from __future__ import annotations

from cprpn._lazy import lazy_exports

_EXPORTS = {
    "default_weights_path": "checkpoint", "load_checkpoint": "checkpoint",
    "load_default_model": "checkpoint", "load_model": "checkpoint", "save_checkpoint": "checkpoint",
    "CONFIGS": "cprpn", "CPRPN": "cprpn", "ModelConfig": "cprpn", "build_model": "cprpn",
    "config_names": "cprpn", "resolve_config": "cprpn",
    "InferenceSession": "export",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
