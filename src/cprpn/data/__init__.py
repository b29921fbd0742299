"""Ground-truth corridor dataset: splits, input encoding, sharded build, PyTorch dataset.

Names are re-exported lazily so that ``build_dataset`` (and its worker processes) never import
torch; ``CorridorDataset`` and friends import it on first use.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "BuildReport": "build", "build_dataset": "build", "make_env_samples": "build",
    "sample_pairs": "build", "dataset_summary": "build",
    "context_map": "encoding", "corridor_mask": "encoding", "encode_input": "encoding",
    "SPLITS": "splits", "Split": "splits", "get_split": "splits", "split_seed_offset": "splits",
    "Sample": "shards", "read_shard": "shards", "read_manifest": "shards",
    "CorridorDataset": "store", "ShardGroupedSampler": "store", "open_dataset": "store",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f"cprpn.data.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cprpn.data' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
