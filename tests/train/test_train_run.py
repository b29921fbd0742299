"""Whole runs: learning, every run-folder file, refusing to overwrite, workers, fine-tuning."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from cprpn.errors import ConfigError
from cprpn.models.checkpoint import load_checkpoint, load_model
from cprpn.train import TrainConfig, train


@pytest.mark.slow
def test_overfits_a_tiny_set_and_writes_every_file(make_cfg, tmp_path):
    out = tmp_path / "run"
    cfg = make_cfg(out, max_train_samples=4, batch_size=1, epochs=6, lr=3e-3, warmup_steps=2,
                   schedule="constant", augment=False, topo_every=5, plot_every_minutes=60.0)
    s = train(cfg)
    assert s["stopped"] == "done" and s["step"] == 24 and s["epoch"] == 6
    hist = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    losses = [r["loss"] for r in hist if r["kind"] == "train"]
    assert len(losses) == 24
    assert np.mean(losses[-4:]) < 0.7 * np.mean(losses[:4])
    vals = [r for r in hist if r["kind"] == "val"]
    assert len(vals) == 6 and all(0 <= r["val_conn"] <= 1 and 0 <= r["val_iou"] <= 1
                                   for r in vals)
    assert any(r["topo"] is not None for r in hist if r["kind"] == "train")
    rows = (out / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("kind,step,epoch") and len(rows) == 1 + len(hist)
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert TrainConfig.from_dict(json.loads((out / "config.json").read_text())) == cfg
    assert json.loads((out / "summary.json").read_text())["step"] == 24
    model = load_model(out / "best.pt")  # directly usable for inference
    assert not model.training
    best = load_checkpoint(out / "best.pt")["extra"]["best"]
    assert best["val_conn"] == max(r["val_conn"] for r in vals)
    with pytest.raises(ConfigError, match="already holds a run"):
        train(cfg)  # never silently overwrite a run
    with pytest.raises(ConfigError, match="different setup"):
        train(cfg.replace(resume=True, lr=1e-3))


def test_worker_processes_load_the_same_batches(make_cfg, assert_identical, tmp_path):
    a = train(make_cfg(tmp_path / "w0", max_steps=3, num_workers=0))
    b = train(make_cfg(tmp_path / "w2", max_steps=3, num_workers=2))
    assert a["step"] == b["step"] == 3
    assert_identical(tmp_path / "w0" / "last.pt", tmp_path / "w2" / "last.pt")


def test_init_weights_starts_a_new_run_from_a_checkpoint(make_cfg, model_cfg, tmp_path):
    from cprpn.models.checkpoint import save_checkpoint
    from cprpn.models.cprpn import build_model

    torch.manual_seed(123)
    src = save_checkpoint(tmp_path / "src.pt", build_model(model_cfg))
    # max_steps=1 with lr ~0: the run's weights are the initial ones, i.e. the given checkpoint's
    out = tmp_path / "ft"
    train(make_cfg(out, init_weights=str(src), max_steps=1, lr=1e-30, schedule="constant",
                   warmup_steps=1, weight_decay=0.0))
    got, want = load_checkpoint(out / "last.pt")["state_dict"], load_checkpoint(src)["state_dict"]
    params = [n for n, _ in build_model(model_cfg).named_parameters()]  # BatchNorm buffers move
    assert all(torch.allclose(got[k], want[k], atol=1e-6) for k in params)
    assert not torch.allclose(want[params[0]], build_model(model_cfg).state_dict()[params[0]])
    with pytest.raises(ConfigError, match="different model config"):
        train(make_cfg(tmp_path / "bad", init_weights=str(src), model="tiny-bilinear",
                       max_steps=1))
