"""Checkpoints that rebuild exactly the model they came from.

A checkpoint is a ``torch.save`` of a plain dict, loadable with ``torch.load(weights_only=True)``::

    {"format": "cprpn-checkpoint", "version": 1,
     "config": ModelConfig.to_dict(),      # plain ints/floats/strings/lists
     "state_dict": {name: tensor},
     "extra": {...},                        # caller's metadata: epoch, metrics, optimizer state
     "planning": {...}}                     # optional, typed: how the planner uses the weights
                                            # (region rule, trained metres/pixel and inflation;
                                            # parsed by cprpn.planning.predictor.PlanningMeta)

Every failure to read one (missing, truncated, not a checkpoint, config or weights that do not
match) raises ``cprpn.errors.WeightsError`` naming the file and the reason.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from cprpn.errors import ConfigError, WeightsError
from cprpn.fsutil import atomic_open

from .cprpn import CPRPN, ModelConfig

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "SHIPPED_WEIGHTS",
    "default_weights_path",
    "weights_path",
    "load_checkpoint",
    "load_default_model",
    "load_model",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "cprpn-checkpoint"
CHECKPOINT_VERSION = 1
_SCALARS = (str, int, float, bool, type(None))


def plain_value(value, where: str):
    """Check/convert ``extra`` content to what torch.load(weights_only=True) accepts."""
    if isinstance(value, np.generic):  # before the scalars: np.float64 subclasses float
        return value.item()
    if isinstance(value, _SCALARS) or isinstance(value, torch.Tensor):
        return value
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, (str, int)):
                raise WeightsError(f"checkpoint extra{where}: key {k!r} must be a str or int")
            out[k] = plain_value(v, f"{where}[{k!r}]")
        return out
    if isinstance(value, (list, tuple)):
        items = [plain_value(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if isinstance(value, list) else tuple(items)
    raise WeightsError(f"checkpoint extra{where} has type {type(value).__name__}; only dicts, "
                       "lists, tuples, tensors, arrays, strings and numbers can be stored")


def save_checkpoint(path: str | os.PathLike, model: CPRPN, *, extra: dict | None = None,
                    planning: dict | None = None, half: bool = False) -> Path:
    """Write config + weights (+ ``extra`` metadata, + the typed ``planning`` field) to ``path``
    atomically; returns the path. ``half`` stores floating tensors as float16 (half the file;
    loading casts them back to the model's float32), for the ablation weights that ship."""
    if not isinstance(model, CPRPN):
        raise WeightsError(f"save_checkpoint needs a CPRPN model, got {type(model).__name__}")
    path = Path(path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": model.config.to_dict(),
        "state_dict": {k: _stored(v, half) for k, v in model.state_dict().items()},
        "extra": plain_value(dict(extra or {}), ""),
    }
    if planning is not None:
        payload["planning"] = plain_value(dict(planning), "['planning']")
    with atomic_open(path) as fh:
        torch.save(payload, fh)
    return path


def _stored(t: torch.Tensor, half: bool) -> torch.Tensor:
    t = t.detach().cpu().clone()
    return t.half() if half and t.is_floating_point() else t


def read_weights_file(path: Path, what: str, map_location: str | torch.device = "cpu"):
    """``torch.load`` of a weights file with tensors and plain data only; WeightsError with one
    line when it is missing or unreadable (shared by CP-RPN and baseline checkpoints)."""
    if not path.is_file():
        raise WeightsError(f"{what} {path} does not exist" if not path.exists()
                           else f"{what} {path} is not a file")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception:  # torch raises RuntimeError, pickle/zip errors, EOFError, ...
        # torch's own message is long and suggests weights_only=False, which would run code
        # from an untrusted file: say what is wrong, nothing more
        raise WeightsError(f"{path} is not a cprpn {what} (the file is corrupt, truncated "
                           f"or not one cprpn wrote)") from None


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """Read and validate a checkpoint dict (format, version, config, state_dict, extra)."""
    path = Path(path)
    ck = read_weights_file(path, "checkpoint", map_location)
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise WeightsError(f"{path} is not a cprpn checkpoint (expected a dict with format="
                           f"{CHECKPOINT_FORMAT!r}; save one with cprpn.models.save_checkpoint)")
    version = ck.get("version")
    if not isinstance(version, int) or not 1 <= version <= CHECKPOINT_VERSION:
        raise WeightsError(f"checkpoint {path} has format version {version!r}; this cprpn reads "
                           f"versions 1..{CHECKPOINT_VERSION}")
    for key, kind in (("config", dict), ("state_dict", dict), ("extra", dict)):
        if not isinstance(ck.get(key), kind):
            raise WeightsError(f"checkpoint {path} has no valid {key!r} entry")
    if not isinstance(ck.get("planning", {}), dict):
        raise WeightsError(f"checkpoint {path} has an invalid 'planning' entry")
    return ck


def load_model(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> CPRPN:
    """Rebuild the model stored in a checkpoint, in eval mode."""
    return model_from_checkpoint(load_checkpoint(path, map_location), path)


def model_from_checkpoint(ck: dict, path: str | os.PathLike = "<checkpoint>") -> CPRPN:
    """Rebuild the model of an already loaded checkpoint dict (see load_checkpoint), eval mode."""
    try:
        config = ModelConfig.from_dict(ck["config"])
    except ConfigError as exc:
        raise WeightsError(f"checkpoint {path}: stored config is invalid: {exc}") from exc
    model = CPRPN(config)
    state = ck["state_dict"]
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [f"{k}: file {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
              for k in own if k in state and (not isinstance(state[k], torch.Tensor)
                                              or state[k].shape != own[k].shape)]
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {', '.join(missing[:3])})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (e.g. {', '.join(unexpected[:3])})")
        if shapes:
            parts.append(f"{len(shapes)} of another shape (e.g. {'; '.join(shapes[:3])})")
        raise WeightsError(f"checkpoint {path}: weights do not match its config: "
                           + ", ".join(parts))
    model.load_state_dict(state, strict=True)
    return model.eval()


# The networks shipped in the package, by the name ``--weights NAME`` (and ``Predictor``)
# accepts beside a path: "lite" the paper-family model of run 6 (MODEL.md), "nano" the fast
# proposer of issue 28 distilled from it (both in MODEL.md).
SHIPPED_WEIGHTS: dict[str, str] = {"lite": "cprpn_cpu.pt", "nano": "cprpn_nano.pt"}
DEFAULT_WEIGHTS = "lite"  # what the learned planners load when no weights are named (MODEL.md: nano
# misses one quality target, the length ratio, so it ships by name only)


def default_weights_path() -> Path:
    """Where the default shipped weights (``DEFAULT_WEIGHTS``) live inside the package."""
    return weights_path(None)


def weights_path(weights: str | os.PathLike | None) -> Path:
    """A shipped network's name (``SHIPPED_WEIGHTS``), a checkpoint path, or None (the default
    network) -> the checkpoint file. A name wins over a same-named file in the working folder
    only when no such file exists."""
    if weights is None:
        weights = DEFAULT_WEIGHTS
    name = str(weights)
    if name in SHIPPED_WEIGHTS and not Path(name).exists():
        return Path(__file__).resolve().parents[1] / "weights" / SHIPPED_WEIGHTS[name]
    return Path(weights)


def load_default_model(map_location: str | torch.device = "cpu") -> CPRPN:
    """The shipped trained model (WeightsError if the package has no weights file)."""
    path = default_weights_path()
    if not path.is_file():
        raise WeightsError(f"no shipped CP-RPN weights at {path}; train a model and save it "
                           "there (or pass a checkpoint path explicitly)")
    return load_model(path, map_location)


def widen_input(model: CPRPN, source: CPRPN) -> None:
    """Load ``source``'s weights into ``model`` that takes more input channels (fine-tuning a
    2-channel checkpoint into a model with the corridor hint).

    Tensors that grew keep their old values in the leading slice; a convolution's new input
    columns start at zero, so the widened model computes exactly what ``source`` did until
    training gives the new channel weight (the new depthwise rows keep their fresh initialisation
    and feed only those zero columns).
    """
    if model.config.in_chans < source.config.in_chans:
        raise ConfigError("widen_input: the model must take at least the source's input channels")
    new, old = model.state_dict(), source.state_dict()
    for k, v in old.items():
        t = new[k]
        if t.shape == v.shape:
            t.copy_(v)
            continue
        if t.dim() != v.dim() or any(a < b for a, b in zip(t.shape, v.shape)):
            raise ConfigError(f"widen_input: {k} cannot grow from {tuple(v.shape)} to {tuple(t.shape)}")
        if t.dim() == 4 and t.shape[1] > v.shape[1]:  # conv input columns: new ones start at 0
            t[:, v.shape[1]:] = 0
        t[tuple(slice(0, n) for n in v.shape)] = v
    model.load_state_dict(new)


# Fields that change which blocks a stage has, or how densely deformable attention samples its
# keys (strides hold no weights), but not the shape of any kept weight: a checkpoint can seed a
# shallower model of the same widths through :func:`shrink_depth`.
DEPTH_FIELDS = ("depths", "stage_types", "offset_strides", "deform_max_side", "drop_path")


def differs_beyond_depth(a, b) -> list[str]:
    """The config fields outside DEPTH_FIELDS in which ModelConfigs ``a`` and ``b`` differ (empty:
    one can seed the other through :func:`shrink_depth`)."""
    da, db = a.to_dict(), b.to_dict()
    return [f for f in da if f not in DEPTH_FIELDS and da[f] != db[f]]


def shrink_depth(model: CPRPN, source: CPRPN) -> None:
    """Load ``source``'s weights into ``model``, a shallower network of the same widths.

    Why: a fast model trains in minutes when it starts from a trained deeper one (layer dropping,
    as DistilBERT starts from every other teacher layer). Per stage, the model's blocks are matched
    from the stage's end backwards to source blocks of the same attention kind, so a kept block
    sees the features it was trained on as closely as the shallower stack allows; stem,
    downsamplings, output norms and decoder copy one to one. ConfigError when a stage has a kind
    the source stage lacks or any tensor differs in shape.
    """
    mc, sc = model.config, source.config
    differs = differs_beyond_depth(mc, sc)
    if differs:
        raise ConfigError(f"shrink_depth: the configs differ in {differs}; only {DEPTH_FIELDS} may")
    rename: dict[str, str] = {}
    for s, (new_kinds, old_kinds) in enumerate(zip(mc.block_kinds(), sc.block_kinds())):
        i = len(old_kinds) - 1
        for j in range(len(new_kinds) - 1, -1, -1):
            while i >= 0 and old_kinds[i] != new_kinds[j]:
                i -= 1
            if i < 0:
                raise ConfigError(f"shrink_depth: stage {s + 1} block {j + 1} ({new_kinds[j]}) has "
                                  f"no source block left of that kind in {old_kinds}")
            rename[f"encoder.stages.{s}.{j}."] = f"encoder.stages.{s}.{i}."
            i -= 1
    old = source.state_dict()
    new = {}
    for k, t in model.state_dict().items():
        src = k
        for a, b in rename.items():
            if k.startswith(a):
                src = b + k[len(a):]
                break
        v = old.get(src)
        if v is None or v.shape != t.shape:
            raise ConfigError(f"shrink_depth: {k} has no source tensor of shape {tuple(t.shape)} ({src})")
        new[k] = v
    model.load_state_dict(new)

