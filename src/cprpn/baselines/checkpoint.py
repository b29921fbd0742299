"""Baseline checkpoints: one file format for every family, and the family registry.

A baseline checkpoint is a ``torch.save`` of a plain dict (``torch.load(weights_only=True)``)::

    {"format": "cprpn-baseline", "version": 1, "name": "mpt",
     "config": {...},          # the family's hyperparameters (rebuilds the same model)
     "state_dict": {...},
     "meta": {"planning": {"resolution_m": 0.1, "max_input_side": 320},   # the view it was
              "train": {...}, ...}}                                       # trained on; budget

Why a separate format from CP-RPN's: the families differ in their config (a dict checked by
each family's ``build_model``), and a planner must never load a baseline as CP-RPN or the other
way round; the ``format`` field makes mixing them a one-line WeightsError.
"""
from __future__ import annotations

import importlib
import os
from pathlib import Path
from types import ModuleType

import torch

from cprpn.errors import ConfigError, WeightsError
from cprpn.fsutil import atomic_open
from cprpn.models.checkpoint import plain_value, read_weights_file

FORMAT = "cprpn-baseline"
VERSION = 1
# family name -> module with NAME, DEFAULT_CONFIG, TINY_CONFIG, NEEDS_PATH, build_model, training_loss
FAMILIES: dict[str, str] = {
    "unet": "cprpn.baselines.unet",
    "mpt": "cprpn.baselines.mpt",
    "mpnet": "cprpn.baselines.mpnet",
}
# the view every baseline is trained on (CorridorDataset net_scale lo = 2 on 0.05 m forests)
DEFAULT_PLANNING = {"resolution_m": 0.1, "max_input_side": 320}


def baseline_view(planning: dict | None = None):
    """The typed view settings (:class:`cprpn.planning.predictor.PlanningMeta`) of a baseline
    checkpoint's ``planning`` field, over :data:`DEFAULT_PLANNING`: the same type and view rule
    CP-RPN's weights use (ConfigError for unknown keys or bad values)."""
    from cprpn.planning.predictor import PlanningMeta

    return PlanningMeta.from_dict({**DEFAULT_PLANNING, **dict(planning or {})})


def family_module(name: str) -> ModuleType:
    """The module of baseline family ``name`` (ConfigError for an unknown name)."""
    if name not in FAMILIES:
        raise ConfigError(f"unknown baseline {name!r}; choose one of: {', '.join(FAMILIES)}")
    return importlib.import_module(FAMILIES[name])


def resolve_config(defaults: dict, given: dict | None, family: str) -> dict:
    """``defaults`` updated with ``given``; unknown keys are an error, not silently ignored."""
    given = dict(given or {})
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise ConfigError(f"{family} config: unknown keys {unknown}; known: {', '.join(sorted(defaults))}")
    return {**defaults, **given}


def default_baseline_weights(name: str) -> Path:
    """Where the shipped weights of baseline ``name`` live: src/cprpn/weights/baselines/<name>.pt."""
    return Path(__file__).resolve().parents[1] / "weights" / "baselines" / f"{name}.pt"


def save_baseline(path: str | os.PathLike, name: str, config: dict, model: torch.nn.Module, *,
                  extra: dict | None = None) -> None:
    """Write a baseline checkpoint atomically; ``extra`` becomes ``meta`` (``planning`` defaults
    to :data:`DEFAULT_PLANNING`, ``train`` to {})."""
    family_module(name)  # refuse names that could not be loaded back
    meta = dict(extra or {})
    meta["planning"] = {**DEFAULT_PLANNING, **dict(meta.get("planning") or {})}
    meta.setdefault("train", {})
    payload = {
        "format": FORMAT, "version": VERSION, "name": name,
        "config": plain_value(dict(config), "['config']"),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "meta": plain_value(meta, "['meta']"),
    }
    with atomic_open(Path(path)) as fh:
        torch.save(payload, fh)


def read_baseline(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """The validated checkpoint dict (format, version, name, config, state_dict, meta)."""
    path = Path(path)
    ck = read_weights_file(path, "baseline checkpoint", map_location)
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise WeightsError(f"{path} is not a baseline checkpoint (expected format {FORMAT!r}; "
                           "CP-RPN weights go to the 'cprpn' planner)")
    if ck.get("version") != VERSION:
        raise WeightsError(f"{path} has baseline format version {ck.get('version')!r}; "
                           f"this cprpn reads {VERSION}")
    for key in ("config", "state_dict", "meta"):
        if not isinstance(ck.get(key), dict):
            raise WeightsError(f"{path} has no valid {key!r} entry")
    if ck.get("name") not in FAMILIES:
        raise WeightsError(f"{path} names an unknown baseline {ck.get('name')!r}")
    return ck


def load_baseline(path: str | os.PathLike, map_location: str | torch.device = "cpu"
                  ) -> tuple[str, dict, torch.nn.Module, dict]:
    """(name, config, model in eval mode, meta) of a baseline checkpoint; WeightsError with one
    line for anything wrong with the file."""
    ck = read_baseline(path, map_location)
    name, config = ck["name"], ck["config"]
    try:
        model = family_module(name).build_model(config)
    except ModuleNotFoundError as e:
        raise WeightsError(f"{path}: the {name!r} baseline module is not available ({e.name})") from None
    except (ConfigError, TypeError, ValueError) as e:
        raise WeightsError(f"{path}: stored {name} config is invalid: {e}") from None
    try:
        model.load_state_dict(ck["state_dict"], strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()
        raise WeightsError(f"{path}: weights do not match the stored {name} config "
                           f"({first[1].strip() if len(first) > 1 else first[0]})") from None
    return name, config, model.eval(), ck["meta"]
