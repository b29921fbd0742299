"""Ground-truth corridor dataset: splits, input encoding, sharded build, PyTorch dataset.

Names are re-exported lazily so that ``build_dataset`` (and its worker processes) never import
torch; ``CorridorDataset`` and friends import it on first use.
"""
from __future__ import annotations

from cprpn._lazy import lazy_exports

_EXPORTS = {
    "BuildReport": "build", "build_dataset": "build", "make_env_samples": "build",
    "sample_pairs": "build", "dataset_summary": "build",
    "context_map": "encoding", "corridor_mask": "encoding", "encode_input": "encoding",
    "SPLITS": "splits", "Split": "splits", "get_split": "splits", "split_seed_offset": "splits",
    "Sample": "shards", "read_shard": "shards", "read_manifest": "shards",
    "CorridorDataset": "store", "ShardGroupedSampler": "store", "open_dataset": "store",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
