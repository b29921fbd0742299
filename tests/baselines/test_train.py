"""train-baseline: a few steps on a tiny dataset, exact resume, export, the CLI's exit codes."""
from __future__ import annotations

import json

import pytest
import torch

from cprpn.baselines.checkpoint import load_baseline
from cprpn.baselines.train import LAST, LOG, export_run, read_run, train_baseline
from cprpn.cli import main
from cprpn.errors import ConfigError


def _weights(path):
    return read_run(path / LAST)["state_dict"]


@pytest.mark.parametrize("name", ["mpt", "unet"])
def test_resume_continues_exactly(tmp_path, tiny_run, name):
    """2 steps + resume to 4 == 4 straight (dropout, PE windows, negatives, sample order);
    4 steps at batch 2 over 6 samples also crosses an epoch boundary."""
    straight = train_baseline(tiny_run(name, tmp_path / "a", max_steps=4), say=lambda s: None)
    assert straight["stopped"] == "max_steps" and straight["samples_seen"] == 8
    train_baseline(tiny_run(name, tmp_path / "b", max_steps=2), say=lambda s: None)
    resumed = train_baseline(tiny_run(name, tmp_path / "b", max_steps=4, resume=True),
                             say=lambda s: None)
    assert resumed["step"] == 4
    a, b = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    log = [json.loads(line) for line in (tmp_path / "b" / LOG).read_text().splitlines()]
    assert [r["step"] for r in log if r["kind"] == "train"] == [1, 2, 3, 4]
    assert any(r["kind"] == "val" and r["val_n"] == 2 for r in log)


def test_budget_and_guards(tmp_path, tiny_run):
    cfg = tiny_run("mpt", tmp_path / "r", max_minutes=1e-6)
    summary = train_baseline(cfg, say=lambda s: None)
    assert summary["stopped"] == "max_minutes" and summary["step"] == 1
    with pytest.raises(ConfigError, match="already holds a run"):
        train_baseline(cfg, say=lambda s: None)
    with pytest.raises(ConfigError, match="seed"):
        train_baseline(tiny_run("mpt", tmp_path / "r", seed=5, resume=True), say=lambda s: None)


def test_export_records_the_budget(tmp_path, tiny_run):
    train_baseline(tiny_run("unet", tmp_path / "r", max_steps=2), say=lambda s: None)
    out = export_run(tmp_path / "r", tmp_path / "unet.pt")
    name, _, model, meta = load_baseline(out)
    assert name == "unet" and not model.training
    t = meta["train"]
    assert t["steps"] == 2 and t["samples_seen"] == 4 and t["minutes"] > 0 and t["cpu_minutes"] > 0
    assert meta["planning"]["max_input_side"] == 320
    assert meta["planning"]["resolution_m"] == pytest.approx(0.05)  # net_scale lo = 1 in the test


def test_cli_train_resume_export(tmp_path, tiny_data, capsys):
    run = tmp_path / "run"
    args = ["train-baseline", "mpt", "--data", tiny_data["train"], "--out", str(run),
            "--size", "tiny", "--max-steps", "1", "--batch-size", "2", "--threads", "1",
            "--max-minutes", "5"]
    assert main(args) == 0
    assert main(args) == 1  # refuses to start over a run
    assert "already holds a run" in capsys.readouterr().err
    assert main(["train-baseline", "mpt", "--out", str(run), "--resume", "--max-steps", "2",
                 "--export", str(tmp_path / "mpt.pt")]) == 0
    assert load_baseline(tmp_path / "mpt.pt")[3]["train"]["steps"] == 2
    assert main(["export-baseline", str(run), str(tmp_path / "again.pt")]) == 0
    assert main(["export-baseline", str(tmp_path / "nothing"), str(tmp_path / "x.pt")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("cprpn export-baseline: error:") and "Traceback" not in err[-1]
