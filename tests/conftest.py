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


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory) -> Path:
    """A randomly initialised ``tiny`` CP-RPN checkpoint (seeded): fast learned-planner tests."""
    from cprpn.models.checkpoint import save_checkpoint
    from cprpn.models.cprpn import build_model

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("weights") / "tiny.pt"
    save_checkpoint(path, build_model("tiny"), extra={"note": "random init for tests"})
    return path
