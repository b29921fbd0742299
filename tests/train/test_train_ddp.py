"""DDP: two gloo processes under torchrun agree on every step and end with identical weights."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cprpn.models.checkpoint import load_checkpoint

BIN = Path(sys.executable).parent


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("torchrun", path=str(BIN)) is None, reason="no torchrun")
def test_ddp_two_processes_gloo_keep_identical_weights(data, tmp_path):
    out = tmp_path / "ddp"
    cmd = [str(BIN / "torchrun"), "--standalone", "--nproc_per_node", "2",
           str(BIN / "cprpn"), "train", "--data", data["train"], "--val-data", data["val"],
           "--out", str(out), "--model", "tiny", "--batch-size", "2", "--epochs", "1",
           "--max-steps", "3", "--threads", "1", "--no-progress", "--device", "cpu"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["world_size"] == 2 and s["step"] == 3 and s["steps_per_epoch"] == 4  # 16 / (2 x 2)
    shas = s["rank_params_sha1"]
    assert len(shas) == 2 and shas[0] == shas[1]
    last = load_checkpoint(out / "last.pt")["extra"]
    assert last["progress"]["world_size"] == 2 and len(last["rng"]) == 2
