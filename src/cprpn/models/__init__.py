"""The CP-RPN network: configs, construction, checkpoints and fast inference."""
from .checkpoint import (
    default_weights_path,
    load_checkpoint,
    load_default_model,
    load_model,
    save_checkpoint,
)
from .cprpn import CONFIGS, CPRPN, ModelConfig, build_model, config_names, resolve_config
from .export import InferenceSession

__all__ = [
    "CONFIGS",
    "CPRPN",
    "InferenceSession",
    "ModelConfig",
    "build_model",
    "config_names",
    "default_weights_path",
    "load_checkpoint",
    "load_default_model",
    "load_model",
    "resolve_config",
    "save_checkpoint",
]
