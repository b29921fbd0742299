"""The CP-RPN trainer: resumable to the exact batch, signal-safe, optionally distributed (DDP).

A run lives in one folder (``TrainConfig.out``)::

    config.json      the TrainConfig of the run (resuming reads it back)
    last.pt          latest state: model + optimiser + scheduler + RNG + position + history
    best.pt          best validation connectivity accuracy (ties: IoU); same layout
    metrics.jsonl    one JSON record per train log window and per validation
    metrics.csv      the same records as a table
    curves.png       training loss and validation metrics against the step
    summary.json     what the last invocation did (why it stopped, best metrics, speed)

One job per module: ``config`` (TrainConfig, the run folder's file names), ``schedule`` (LR
warm-up and decay), ``sampling`` (epoch order, rank split, loaders), ``state`` (checkpoints, RNG
streams, stop flag: exact resume), ``distributed`` (process group, device, collectives),
``metrics`` (log windows, validation, metrics files) and ``trainer`` (the loop). The curves are
drawn by ``cprpn.viz.plot_curves``. ``batch_size`` is per process; a step is the same samples
whatever the world size.
"""
from cprpn.train.config import (BEST, CONFIG_FILE, CURVES_PNG, LAST, METRICS_CSV, METRICS_JSONL,
                                SUMMARY, TrainConfig, load_run_config)
from cprpn.train.metrics import CSV_FIELDS, evaluate, write_metrics
from cprpn.train.sampling import epoch_order, rank_indices
from cprpn.train.schedule import lr_factor, resolve_warmup
from cprpn.train.state import params_sha1
from cprpn.train.trainer import Trainer, train

__all__ = [
    "BEST", "CONFIG_FILE", "CSV_FIELDS", "CURVES_PNG", "LAST", "METRICS_CSV", "METRICS_JSONL",
    "SUMMARY", "TrainConfig", "Trainer", "epoch_order", "evaluate", "load_run_config",
    "lr_factor", "params_sha1", "rank_indices", "resolve_warmup", "train", "write_metrics",
]
