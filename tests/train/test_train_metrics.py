"""Log windows, the best-checkpoint rule and the metrics files."""
from __future__ import annotations

import json

import pytest

from cprpn.train import CSV_FIELDS, write_metrics
from cprpn.train.metrics import LossWindow, better


def test_loss_window_means_each_part_over_the_steps_that_computed_it():
    w = LossWindow()
    w.add({"total": 1.0, "ce": 0.5, "topo": 0.3}, grad_norm=2.0, seconds=1.0)
    w.add({"total": 3.0, "ce": 1.5}, grad_norm=None, seconds=3.0)  # skipped update, no L_topo
    rec = w.record(step=2, epoch=0, elapsed_s=4.0, lr=1e-3)
    assert rec["loss"] == 2.0 and rec["ce"] == 1.0 and rec["conn"] is None
    assert rec["topo"] == pytest.approx(0.3)  # one step computed it
    assert rec["grad_norm"] == 1.0  # summed over the window's steps, skipped ones add nothing
    assert rec["steps_per_s"] == 0.5
    w.reset()
    w.add({"total": 1.0, "ce": 1.0}, grad_norm=1.0, seconds=1.0)
    assert w.record(3, 0, 5.0, 1e-3)["topo"] is None  # the old window's L_topo is gone


def test_better_prefers_connectivity_then_iou():
    best = {"val_conn": 0.5, "val_iou": 0.4}
    assert better(best, None)
    assert better({"val_conn": 0.6, "val_iou": 0.1}, best)
    assert better({"val_conn": 0.5, "val_iou": 0.41}, best)
    assert not better({"val_conn": 0.5, "val_iou": 0.4}, best)


def test_write_metrics_rewrites_both_files_from_the_history(tmp_path):
    hist = [{"kind": "train", "step": 1, "loss": 0.7}, {"kind": "val", "step": 1, "val_iou": 0.2,
                                                       "unlisted": 1}]
    write_metrics(tmp_path, hist)
    write_metrics(tmp_path, hist[:1])  # a resumed run drops what came after its checkpoint
    assert [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()] == hist[:1]
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert rows[0] == ",".join(CSV_FIELDS) and len(rows) == 2
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind
