"""What the trainer measures and records: train log windows, validation, the metrics files.

Records are plain dicts kept in the run's ``history`` (saved in every checkpoint), and the
metrics files are rewritten from the whole history, so after a resume they match the checkpoint
exactly: records the stopped run logged after its last checkpoint disappear.
"""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import torch

from cprpn.fsutil import atomic_write
from cprpn.losses import ce_loss, connectivity_loss
from cprpn.metrics_seg import batch_metrics
from cprpn.train.config import METRICS_CSV, METRICS_JSONL, TrainConfig
from cprpn.train.distributed import Dist, all_sum
from cprpn.train.sampling import make_loader

CSV_FIELDS = ["kind", "step", "epoch", "elapsed_s", "lr", "loss", "ce", "conn", "topo", "distill",
              "grad_norm", "steps_per_s", "val_loss", "val_ce", "val_conn_loss", "val_iou",
              "val_conn", "val_region_px", "val_n", "best"]


class LossWindow:
    """Running means of the loss parts over one log window.

    L_topo runs only every ``topo_every`` steps, so its mean is over the steps that computed it;
    the gradient norm is left out on skipped (non-finite) updates.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Start a new window."""
        self.sums: dict[str, float] = {}
        self.steps = 0
        self.topo_steps = 0
        self.seconds = 0.0

    def add(self, parts: dict[str, float], grad_norm: float | None, seconds: float) -> None:
        """One step's loss parts, gradient norm (None when skipped) and wall time."""
        self.seconds += seconds
        self.steps += 1
        for k, v in parts.items():
            if k != "topo":
                self.sums[k] = self.sums.get(k, 0.0) + v
        if "topo" in parts:
            self.sums["topo"] = self.sums.get("topo", 0.0) + parts["topo"]
            self.topo_steps += 1
        if grad_norm is not None:
            self.sums["grad_norm"] = self.sums.get("grad_norm", 0.0) + grad_norm

    def record(self, step: int, epoch: int, elapsed_s: float, lr: float) -> dict[str, Any]:
        """The window's train record (``steps_per_s`` included)."""
        n, w = self.steps, self.sums
        return {"kind": "train", "step": step, "epoch": epoch, "elapsed_s": elapsed_s,
                "lr": lr, "loss": w.get("total", 0) / n, "ce": w.get("ce", 0) / n,
                "conn": w["conn"] / n if "conn" in w else None,
                "topo": w["topo"] / self.topo_steps if self.topo_steps else None,
                "distill": w["distill"] / n if "distill" in w else None,
                "grad_norm": w["grad_norm"] / n if "grad_norm" in w else None,
                "steps_per_s": n / max(self.seconds, 1e-9)}


@torch.no_grad()
def evaluate(model: torch.nn.Module, dataset: Any, cfg: TrainConfig, device: torch.device,
             d: Dist | None = None, threshold: float = 0.5) -> dict[str, float]:
    """Validation metrics: IoU, connectivity accuracy (region = p > threshold, start and goal
    connected in region ∩ free), mean region px, mean CE and CE + lambda_conn * L_conn
    (L_topo is left out: too slow to run on every sample). Sharded over DDP ranks."""
    d = d or Dist()
    n = len(dataset) if cfg.max_val_samples is None else min(len(dataset), cfg.max_val_samples)
    indices = list(range(d.rank, n, d.world))
    was_training = model.training
    model.eval()
    sums = [0.0] * 6  # count, iou, conn, region, ce, conn_loss
    try:
        loader = make_loader(dataset, indices, cfg.batch_size, cfg.num_workers, cfg.seed,
                             device.type == "cuda")
        for batch in loader:
            x = batch["input"].to(device)
            y = batch["target"].to(device)
            free = batch["free"].to(device)
            logits = model(x).float()
            prob = torch.softmax(logits, dim=1)[:, 1]
            bs = x.shape[0]
            ce = float(ce_loss(logits, y, cfg.class_weight))
            cl = float(connectivity_loss(prob, cfg.conn_tau, free))
            m = batch_metrics((prob > threshold).cpu().numpy(), batch["target"].numpy() > 0,
                              batch["free"].numpy(), batch["start"].numpy(),
                              batch["goal"].numpy())
            sums[0] += bs
            sums[1] += sum(m["iou"])
            sums[2] += sum(m["conn"])
            sums[3] += sum(m["region_px"])
            sums[4] += ce * bs
            sums[5] += cl * bs
    finally:
        model.train(was_training)
    sums = all_sum(sums, d, device)
    cnt = max(sums[0], 1.0)
    conn_w = cfg.lambda_conn if cfg.use_conn else 0.0
    return {"val_n": int(sums[0]), "val_iou": sums[1] / cnt, "val_conn": sums[2] / cnt,
            "val_region_px": sums[3] / cnt, "val_ce": sums[4] / cnt,
            "val_conn_loss": sums[5] / cnt, "val_loss": (sums[4] + conn_w * sums[5]) / cnt}


def better(val: dict[str, float], best: dict[str, float] | None) -> bool:
    """Whether ``val`` beats ``best``: connectivity accuracy first, IoU breaks ties."""
    if best is None:
        return True
    return (val["val_conn"], val["val_iou"]) > (best["val_conn"], best["val_iou"])


def write_metrics(run_dir: Path, history: list[dict[str, Any]]) -> None:
    """metrics.jsonl and metrics.csv from the full history (atomic rewrites, so a resumed run's
    files always match its checkpoint)."""
    atomic_write(run_dir / METRICS_JSONL, "".join(json.dumps(r) + "\n" for r in history))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    w.writeheader()
    for r in history:
        w.writerow(r)
    atomic_write(run_dir / METRICS_CSV, buf.getvalue())
