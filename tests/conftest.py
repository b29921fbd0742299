"""Shared test fixtures: the real maps from other projects (read-only) and a tiny checkpoint.

``shared_maps`` is the one way a test reaches ``../shared/maps`` ($CPRPN_MAPS_DIR, ../shared/maps
beside the repository, or /work/shared/maps): a test that asks for it is skipped, not crashed,
when the folder is absent (CI warns loudly in that case, see .ci/run).
"""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from cprpn.bench.suites import default_maps_dir

SHARED_MAPS = default_maps_dir()  # None when absent; prefer the fixture below


@pytest.fixture(scope="session")
def shared_maps() -> Path:
    """The shared real-maps folder; skips the test when it is not there."""
    if SHARED_MAPS is None or not Path(SHARED_MAPS).is_dir():
        pytest.skip("shared real maps not found (set CPRPN_MAPS_DIR or provide ../shared/maps)")
    return Path(SHARED_MAPS)


def _build_tiny_sets(root: Path, train_envs: int, train_pairs: int, envs_per_shard: int,
                     val_envs: int, val_pairs: int = 2) -> dict[str, str]:
    from cprpn.data.build import build_dataset

    kw = dict(size_px=64, envs_per_shard=envs_per_shard, halfwidth_px=3.0, progress=False)
    build_dataset(root / "train", n_envs=train_envs, pairs_per_env=train_pairs, **kw)
    build_dataset(root / "val", n_envs=val_envs, pairs_per_env=val_pairs, seed_offset=100_000, **kw)
    return {"train": str(root / "train"), "val": str(root / "val")}


@pytest.fixture(scope="session")
def build_tiny_sets():
    """``build(root, train_envs, train_pairs, envs_per_shard, val_envs)``: train/val datasets of
    64 px forests under ``root`` (the trainer's and the baselines' tests)."""
    return _build_tiny_sets


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory) -> Path:
    """A randomly initialised ``tiny`` CP-RPN checkpoint (seeded): fast learned-planner tests."""
    from cprpn.models.checkpoint import save_checkpoint
    from cprpn.models.cprpn import build_model

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("weights") / "tiny.pt"
    save_checkpoint(path, build_model("tiny"), extra={"note": "random init for tests"})
    return path


@pytest.fixture(scope="session")
def tiny_baseline_kwargs():
    """``make(name)``: constructor kwargs that build a learned-baseline planner on a tiny model
    (``model=``), {} for every other planner, None when the baseline's module is not there.

    The masked baselines get a head that calls every token/pixel "path" (zero weights, bias for
    class 1), so their mask is the whole map and planner tests are about the planner, not about
    what an untrained network happens to predict.
    """
    import importlib

    from cprpn.planning.registry import PLANNERS

    def make(name: str) -> dict | None:
        module, _, fixed = PLANNERS[name]
        if not module.startswith("cprpn.baselines."):
            return {}
        family = fixed.get("family", "mpnet")
        try:
            mod = importlib.import_module(f"cprpn.baselines.{family}")
            importlib.import_module(module)
        except ModuleNotFoundError:
            return None
        torch.manual_seed(0)
        model = mod.build_model(mod.TINY_CONFIG)
        if family in ("unet", "mpt"):
            with torch.no_grad():
                model.head.weight.zero_()
                model.head.bias.copy_(torch.tensor([0.0, 1.0]))
        return {"model": model}
    return make
