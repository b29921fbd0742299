"""The CP-RPN trainer: resumable to the exact batch, signal-safe, optionally distributed (DDP).

A run lives in one folder (``TrainConfig.out``)::

    config.json      the TrainConfig of the run (resuming reads it back)
    last.pt          latest state: model + optimiser + scheduler + RNG + position + history
    best.pt          best validation connectivity accuracy (ties: IoU); same layout
    metrics.jsonl    one JSON record per train log window and per validation
    metrics.csv      the same records as a table
    curves.png       training loss and validation metrics against the step
    summary.json     what the last invocation did (why it stopped, best metrics, speed)

Both checkpoints are ordinary ``cprpn.models.checkpoint`` files, so
``load_model(run / "best.pt")`` gives the network for inference directly; training state sits in
the checkpoint's ``extra``.

Exact resume. The sample order of epoch ``e`` is a pure function of (seed, e) (shard-grouped
shuffle, see ``epoch_order``), augmentation of item ``i`` a pure function of (seed, e, i) (done
by ``CorridorDataset``), and the python/numpy/torch RNG states are saved with every checkpoint
(per rank), so stopping after any step and resuming continues with the very next batch and,
with ``num_workers`` and thread count unchanged, reproduces the uninterrupted run's weights
bit for bit. Nothing outside the training step draws from the global RNGs: every DataLoader
gets its own generator.

Stopping. SIGINT/SIGTERM set a flag; the current step finishes, ``last.pt`` is written and
``train`` returns (a second SIGINT aborts at once). ``max_minutes`` and ``max_steps`` stop the
same way. In DDP all ranks agree on every stop/checkpoint decision through one all-reduce
per step, so they never diverge.

Distributed. Under ``torchrun`` (RANK/WORLD_SIZE set) the trainer joins the process group
(nccl on CUDA, gloo on CPU) and wraps the model in DDP. Global batch ``g`` of an epoch is
``order[g*W*b : (g+1)*W*b]`` and rank ``r`` takes its ``r``-th slice of ``b``, so ``step``
means the same samples whatever the world size. ``batch_size`` is per process. Only rank 0
writes files. Validation is sharded over ranks and summed.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import random
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Sampler

from cprpn.data.store import CorridorDataset, ShardGroupedSampler
from cprpn.errors import ConfigError, CprpnError, DatasetError
from cprpn.losses import CompositeLoss, ce_loss, connectivity_loss
from cprpn.metrics_seg import batch_metrics
from cprpn.models.checkpoint import load_checkpoint, save_checkpoint
from cprpn.models.cprpn import build_model, resolve_config

CONFIG_FILE = "config.json"
LAST = "last.pt"
BEST = "best.pt"
METRICS_JSONL = "metrics.jsonl"
METRICS_CSV = "metrics.csv"
CURVES_PNG = "curves.png"
SUMMARY = "summary.json"


@dataclass
class TrainConfig:
    """Everything a training run depends on; saved as ``config.json`` in the run folder."""

    # --- data and run folder
    data: list[str] = field(default_factory=list)  # training folder(s) (cprpn build-dataset)
    val_data: list[str] | None = None  # held-out dataset folder(s); None = no validation/best.pt
    out: str = "runs/cprpn"  # run folder: checkpoints, logs, curves
    model: str | dict = "cpu"  # model config name (cprpn.models.CONFIGS) or a dict of fields
    init_weights: str | None = None  # start a NEW run from these weights (e.g. the shipped
    # checkpoint; its model config is used and must match ``model`` when both are given)
    # --- optimisation (paper: Adam b=(0.9, 0.98), 3,200 warm-up steps, wd 1e-5, batch 4, 14 ep)
    batch_size: int = 4  # samples per step per process (world size W: W * batch_size per step)
    epochs: int = 14  # passes over the training set; sets the LR schedule's length
    lr: float = 5e-4  # peak learning rate, reached at the end of warm-up (MPT's Noam: ~7.8e-4)
    warmup_steps: int | None = None  # linear warm-up; None = min(3200, 5 % of all steps)
    schedule: str = "cosine"  # after warm-up: "cosine" (to min_lr_ratio * lr), "invsqrt" (Noam),
    # or "constant"
    min_lr_ratio: float = 0.01  # cosine floor as a fraction of lr
    betas: tuple[float, float] = (0.9, 0.98)  # Adam betas (paper)
    eps: float = 1e-9  # Adam epsilon (MPT)
    weight_decay: float = 1e-5  # decoupled (AdamW), as the paper's citation of Loshchilov & Hutter
    grad_clip: float = 1.0  # max global gradient norm; 0 disables clipping
    # --- loss (paper: lambda_conn 1.0, lambda_topo 0.05, topo every 10 batches)
    lambda_conn: float = 1.0  # weight of L_conn
    lambda_topo: float = 0.05  # weight of L_topo
    topo_every: int = 10  # L_topo on steps where step % topo_every == 0
    use_conn: bool = True  # ablation switch: False drops L_conn
    use_topo: bool = True  # ablation switch: False drops L_topo
    class_weight: list[float] | None = None  # CE weights [background, corridor]; None = plain CE
    conn_tau: float = 0.1  # temperature of L_conn's sigmoid
    topo_downsample: int = 1  # max-pool factor before persistence (1 = full resolution)
    topo_metric: str = "bottleneck"  # diagram distance: "bottleneck", "wasserstein", "hausdorff"
    # --- data pipeline
    augment: bool = True  # random flips / quarter turns (dihedral), drawn per (seed, epoch, item)
    num_workers: int = 0  # DataLoader worker processes (0 = load in the training process)
    shard_group: int = 2  # shuffle shards in groups of this many (keeps shard decoding rare)
    max_train_samples: int | None = None  # use only the first N training samples
    max_val_samples: int | None = None  # validate on the first N validation samples only
    # --- run control
    seed: int = 0  # seeds init, sample order, augmentation and every RNG
    threads: int = 0  # torch intra-op threads per process; 0 = leave torch's default
    device: str = "auto"  # "auto" (cuda if available, else cpu), "cpu", "cuda"
    amp: bool = False  # bfloat16 autocast (CUDA only; ignored on CPU)
    checkpoint_every_steps: int = 500  # write last.pt every N steps ...
    checkpoint_every_minutes: float = 10.0  # ... and at least this often (0 = off)
    val_every_steps: int | None = None  # also validate every N steps (always at each epoch end)
    log_every_steps: int = 20  # train record (mean losses, lr, steps/s) every N steps
    plot_every_minutes: float | None = 5.0  # redraw curves.png at a validation at most this
    # often, and at the end (drawing costs ~1 s); None = never draw
    max_steps: int | None = None  # stop after this many steps in total (schedule unchanged)
    max_minutes: float | None = None  # stop after this many minutes of this invocation
    resume: bool = False  # continue from out/last.pt (starts fresh if there is none)
    progress: bool = True  # tqdm progress bar on rank 0

    # Fields that may differ between a run and its resumption (they do not change the maths).
    OPERATIONAL = ("out", "resume", "num_workers", "threads", "device", "checkpoint_every_steps",
                   "checkpoint_every_minutes", "log_every_steps", "max_steps", "max_minutes",
                   "progress", "data", "val_data", "plot_every_minutes")

    def __post_init__(self) -> None:
        if isinstance(self.data, (str, os.PathLike)):
            self.data = [str(self.data)]
        self.data = [str(d) for d in self.data]
        if isinstance(self.val_data, (str, os.PathLike)):
            self.val_data = [str(self.val_data)]
        if self.val_data is not None:
            self.val_data = [str(d) for d in self.val_data] or None
        self.out = str(self.out)
        self.betas = tuple(float(b) for b in self.betas)
        if self.class_weight is not None:
            self.class_weight = [float(v) for v in self.class_weight]
        self._validate()

    def _validate(self) -> None:
        def need(ok: bool, msg: str) -> None:
            if not ok:
                raise ConfigError(f"train config: {msg}")

        need(self.batch_size >= 1, f"batch_size must be >= 1, got {self.batch_size}")
        need(self.epochs >= 1, f"epochs must be >= 1, got {self.epochs}")
        need(self.lr > 0 and math.isfinite(self.lr), f"lr must be > 0, got {self.lr}")
        need(self.warmup_steps is None or self.warmup_steps >= 0,
             f"warmup_steps must be >= 0, got {self.warmup_steps}")
        need(self.schedule in ("cosine", "invsqrt", "constant"),
             f"schedule must be cosine, invsqrt or constant, got {self.schedule!r}")
        need(0 <= self.min_lr_ratio <= 1,
             f"min_lr_ratio must be in [0, 1], got {self.min_lr_ratio}")
        need(len(self.betas) == 2 and all(0 <= b < 1 for b in self.betas),
             f"betas must be two values in [0, 1), got {self.betas}")
        need(self.eps > 0 and self.weight_decay >= 0 and self.grad_clip >= 0,
             "eps must be > 0, weight_decay and grad_clip >= 0")
        need(self.topo_every >= 1 and self.conn_tau > 0 and self.topo_downsample >= 1,
             "topo_every >= 1, conn_tau > 0 and topo_downsample >= 1 are required")
        need(self.topo_metric in ("bottleneck", "wasserstein", "hausdorff"),
             f"topo_metric must be bottleneck, wasserstein or hausdorff, got {self.topo_metric!r}")
        need(self.class_weight is None or len(self.class_weight) == 2,
             f"class_weight needs 2 values, got {self.class_weight}")
        need(self.num_workers >= 0 and self.shard_group >= 1 and self.threads >= 0,
             "num_workers >= 0, shard_group >= 1, threads >= 0 are required")
        need(self.device in ("auto", "cpu", "cuda"),
             f"device must be auto, cpu or cuda, got {self.device!r}")
        need(self.checkpoint_every_steps >= 1 and self.checkpoint_every_minutes >= 0
             and self.log_every_steps >= 1, "checkpoint/log intervals must be positive")
        for name in ("val_every_steps", "max_steps", "max_train_samples", "max_val_samples"):
            v = getattr(self, name)
            need(v is None or v >= 1, f"{name} must be >= 1 or None, got {v}")
        need(self.plot_every_minutes is None or self.plot_every_minutes >= 0,
             f"plot_every_minutes must be >= 0 or None, got {self.plot_every_minutes}")
        need(self.max_minutes is None or self.max_minutes > 0,
             f"max_minutes must be > 0, got {self.max_minutes}")
        need(isinstance(self.model, (str, dict)), "model must be a config name or a dict")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Build from a dict; unknown keys raise ConfigError instead of being ignored."""
        if not isinstance(d, dict):
            raise ConfigError(f"train config must be a dict, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"train config: unknown keys {unknown}; known keys: "
                              f"{', '.join(sorted(names))}")
        try:
            return cls(**d)
        except TypeError as exc:
            raise ConfigError(f"train config: {exc}") from exc

    def replace(self, **changes: Any) -> TrainConfig:
        return TrainConfig.from_dict({**self.to_dict(), **changes})


def load_run_config(run_dir: str | os.PathLike) -> TrainConfig:
    """The TrainConfig saved in a run folder (ConfigError when there is none)."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise ConfigError(f"{path} not found: {run_dir} is not a training run folder")
    try:
        return TrainConfig.from_dict(json.loads(path.read_text()))
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path} is not valid JSON: {exc}") from exc


# --- small pieces -------------------------------------------------------------------------------

def _atomic_write(path: Path, data: bytes | str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data.encode() if isinstance(data, str) else data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def resolve_warmup(cfg: TrainConfig, total_steps: int) -> int:
    """Warm-up steps: the configured value, or min(3200, 5 % of the run) (3,200 at paper scale)."""
    if cfg.warmup_steps is not None:
        return int(cfg.warmup_steps)
    return max(1, min(3200, round(0.05 * total_steps)))


def lr_factor(step: int, warmup: int, total: int, schedule: str, min_ratio: float) -> float:
    """Multiplier of the peak LR for the update after ``step`` completed steps.

    Linear warm-up from 1/warmup to 1 over ``warmup`` updates, then cosine decay to
    ``min_ratio`` at ``total``, Noam's inverse square root (sqrt(warmup / step)), or constant.
    """
    s = step + 1
    if warmup > 0 and s <= warmup:
        return s / warmup
    if schedule == "constant":
        return 1.0
    if schedule == "invsqrt":
        return math.sqrt(max(warmup, 1) / s)
    progress = min(1.0, (s - warmup) / max(1, total - warmup))
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def epoch_order(dataset: Any, seed: int, epoch: int, group: int) -> np.ndarray:
    """The sample order of one epoch: a pure function of (seed, epoch).

    Shards in a random order, ``group`` at a time, samples shuffled inside each group (the data
    store's ``ShardGroupedSampler``), so each shard is decoded about once per epoch.
    """
    s = ShardGroupedSampler(dataset, group=group, seed=seed)
    s.set_epoch(epoch)
    return np.fromiter(iter(s), dtype=np.int64)


class _ListSampler(Sampler[int]):
    """Yields a fixed list of indices (this rank's part of the epoch from a given batch on)."""

    def __init__(self, indices: list[int]) -> None:
        self.indices = indices

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)


def rank_indices(order: np.ndarray, start_batch: int, n_batches: int, batch: int,
                 rank: int, world: int) -> list[int]:
    """Indices rank ``rank`` reads for global batches ``start_batch .. n_batches - 1``."""
    out: list[int] = []
    for g in range(start_batch, n_batches):
        base = g * world * batch + rank * batch
        out.extend(int(i) for i in order[base:base + batch])
    return out


def _worker_init(_: int) -> None:
    # Ctrl-C (and a group-wide SIGTERM) reach the workers too: they ignore them so the trainer
    # can finish its step and save; they still exit when the trainer does.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _loader(dataset: Any, indices: list[int], batch: int, workers: int, seed: int,
            pin: bool) -> DataLoader:
    # An explicit generator: creating/iterating a DataLoader must not draw from the global RNG.
    gen = torch.Generator().manual_seed(seed)
    return DataLoader(dataset, batch_size=batch, sampler=_ListSampler(indices), drop_last=False,
                      num_workers=workers, generator=gen, pin_memory=pin,
                      worker_init_fn=_worker_init if workers > 0 else None,
                      persistent_workers=False)


def _rng_state() -> dict[str, Any]:
    np_state = np.random.get_state(legacy=False)
    state = {
        "python": random.getstate(),
        "numpy": {"bit_generator": np_state["bit_generator"],
                  "key": torch.from_numpy(np_state["state"]["key"].astype(np.int64)),
                  "pos": int(np_state["state"]["pos"]), "has_gauss": int(np_state["has_gauss"]),
                  "gauss": float(np_state["gauss"])},
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state({"bit_generator": n["bit_generator"],
                         "state": {"key": n["key"].numpy().astype(np.uint32), "pos": n["pos"]},
                         "has_gauss": n["has_gauss"], "gauss": n["gauss"]})
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(state["cuda"])


def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def params_sha1(model: torch.nn.Module) -> str:
    """Hash of every parameter's bytes (to check that DDP ranks hold identical weights)."""
    h = hashlib.sha1()
    for name, p in model.named_parameters():
        h.update(name.encode())
        h.update(p.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


class _StopFlag:
    """SIGINT/SIGTERM handler: the first signal asks for a clean stop, a second SIGINT aborts."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _StopFlag:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum: int, _frame: Any) -> None:
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum
        print(f"\n[train] {signal.Signals(signum).name}: stopping after this step and saving "
              "last.pt (Ctrl-C again to abort without saving)", file=sys.stderr, flush=True)

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)


# --- metrics files -------------------------------------------------------------------------------

CSV_FIELDS = ["kind", "step", "epoch", "elapsed_s", "lr", "loss", "ce", "conn", "topo",
              "grad_norm", "steps_per_s", "val_loss", "val_ce", "val_conn_loss", "val_iou",
              "val_conn", "val_region_px", "val_n", "best"]


def write_metrics(run_dir: Path, history: list[dict[str, Any]]) -> None:
    """metrics.jsonl and metrics.csv from the full history (atomic rewrites, so a resumed run's
    files always match its checkpoint)."""
    _atomic_write(run_dir / METRICS_JSONL, "".join(json.dumps(r) + "\n" for r in history))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    w.writeheader()
    for r in history:
        w.writerow(r)
    _atomic_write(run_dir / METRICS_CSV, buf.getvalue())


def plot_curves(history: list[dict[str, Any]], path: Path) -> None:
    """Training losses and validation metrics against the step, as one PNG."""
    from matplotlib.figure import Figure  # no pyplot: no global backend state is touched

    tr = [r for r in history if r["kind"] == "train"]
    va = [r for r in history if r["kind"] == "val"]
    fig = Figure(figsize=(11, 7), dpi=90)
    axes = fig.subplots(2, 2)
    ax = axes[0][0]
    for key in ("loss", "ce", "conn"):
        pts = [(r["step"], r[key]) for r in tr if r.get(key) is not None]
        if pts:
            ax.plot(*zip(*pts), label=key)
    pts = [(r["step"], r["topo"]) for r in tr if r.get("topo") is not None]
    if pts:
        ax.plot(*zip(*pts), label="topo", alpha=0.7)
    ax.set_title("training loss (window means)")
    ax.set_xlabel("step")
    ax = axes[0][1]
    for key in ("val_loss", "val_ce"):
        pts = [(r["step"], r[key]) for r in va]
        if pts:
            ax.plot(*zip(*pts), marker="o", label=key)
    ax.set_title("validation loss")
    ax.set_xlabel("step")
    ax = axes[1][0]
    for key, lab in (("val_conn", "connectivity acc."), ("val_iou", "IoU")):
        pts = [(r["step"], r[key]) for r in va]
        if pts:
            ax.plot(*zip(*pts), marker="o", label=lab)
    ax.set_ylim(0, 1)
    ax.set_title("validation connectivity / IoU")
    ax.set_xlabel("step")
    ax = axes[1][1]
    pts = [(r["step"], r["val_region_px"]) for r in va]
    if pts:
        ax.plot(*zip(*pts), marker="o")
    ax.set_title("validation mean region (px)")
    ax.set_xlabel("step")
    for ax in (axes[0][0], axes[0][1], axes[1][0]):
        if ax.get_legend_handles_labels()[1]:
            ax.legend(loc="best", fontsize=8)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.08, top=0.95, wspace=0.2, hspace=0.35)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    _atomic_write(path, buf.getvalue())


# --- distributed ---------------------------------------------------------------------------------

@dataclass
class _Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    owns_group: bool = False  # we initialised the process group (so we destroy it)

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1


def _setup_dist(want_cuda: bool) -> _Dist:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return _Dist()
    rank = int(os.environ["RANK"])
    local = int(os.environ.get("LOCAL_RANK", rank))
    owns = False
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if want_cuda else "gloo")
        owns = True
    return _Dist(rank, world, local, owns)


def _all_max(values: list[float], d: _Dist, device: torch.device) -> list[float]:
    if not d.active:
        return values
    t = torch.tensor(values, dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return t.tolist()


def _all_sum(values: list[float], d: _Dist, device: torch.device) -> list[float]:
    if not d.active:
        return values
    t = torch.tensor(values, dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t.tolist()


# --- validation ----------------------------------------------------------------------------------

@torch.no_grad()
def evaluate(model: torch.nn.Module, dataset: Any, cfg: TrainConfig, device: torch.device,
             d: _Dist | None = None, threshold: float = 0.5) -> dict[str, float]:
    """Validation metrics: IoU, connectivity accuracy (region = p > threshold, start and goal
    connected in region ∩ free), mean region px, mean CE and CE + lambda_conn * L_conn
    (L_topo is left out: too slow to run on every sample). Sharded over DDP ranks."""
    d = d or _Dist()
    n = len(dataset) if cfg.max_val_samples is None else min(len(dataset), cfg.max_val_samples)
    indices = list(range(d.rank, n, d.world))
    was_training = model.training
    model.eval()
    sums = [0.0] * 6  # count, iou, conn, region, ce, conn_loss
    try:
        loader = _loader(dataset, indices, cfg.batch_size, cfg.num_workers, cfg.seed,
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
    sums = _all_sum(sums, d, device)
    cnt = max(sums[0], 1.0)
    conn_w = cfg.lambda_conn if cfg.use_conn else 0.0
    return {"val_n": int(sums[0]), "val_iou": sums[1] / cnt, "val_conn": sums[2] / cnt,
            "val_region_px": sums[3] / cnt, "val_ce": sums[4] / cnt,
            "val_conn_loss": sums[5] / cnt, "val_loss": (sums[4] + conn_w * sums[5]) / cnt}


def _better(val: dict[str, float], best: dict[str, float] | None) -> bool:
    """Connectivity accuracy first, IoU breaks ties."""
    if best is None:
        return True
    return (val["val_conn"], val["val_iou"]) > (best["val_conn"], best["val_iou"])


# --- the trainer ---------------------------------------------------------------------------------

def _check_resume_config(saved: dict[str, Any], cfg: TrainConfig) -> None:
    now = cfg.to_dict()
    diff = [k for k in now if k not in TrainConfig.OPERATIONAL and saved.get(k) != now[k]]
    if diff:
        detail = "; ".join(f"{k}: run has {saved.get(k)!r}, given {now[k]!r}" for k in diff)
        raise ConfigError(f"cannot resume with a different setup ({detail}); only "
                          f"{', '.join(TrainConfig.OPERATIONAL)} may change on resume")


def train(cfg: TrainConfig | dict[str, Any]) -> dict[str, Any]:
    """Train (or resume) a CP-RPN run; returns a summary dict (also written to summary.json).

    ``summary["stopped"]`` is "done" (all epochs), "max_steps", "max_minutes" or "signal".
    """
    if isinstance(cfg, dict):
        cfg = TrainConfig.from_dict(cfg)
    t_start = time.monotonic()
    if not cfg.data:
        raise ConfigError("train config: no training data folder given (data)")
    want_cuda = cfg.device == "cuda" or (cfg.device == "auto" and torch.cuda.is_available())
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device 'cuda' requested but CUDA is not available")
    d = _setup_dist(want_cuda)
    if want_cuda:
        torch.cuda.set_device(d.local_rank)
        device = torch.device("cuda", d.local_rank)
        # fixed 480 x 480 inputs: let cuDNN pick kernels; TF32 matmuls (CUDA runs are not
        # bit-reproducible anyway)
        torch.backends.cudnn.benchmark = True
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    else:
        device = torch.device("cpu")
        # Denormal floats (tiny activations/gradients late in training) are ~100x slower on x86
        # CPUs; flushing them to zero costs no accuracy that matters here.
        torch.set_flush_denormal(True)
    prev_threads = torch.get_num_threads()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    run_dir = Path(cfg.out)
    say = (lambda msg: print(f"[train] {msg}", flush=True)) if d.main else (lambda msg: None)
    try:
        return _train(cfg, d, device, run_dir, t_start, say)
    finally:
        torch.set_num_threads(prev_threads)
        if d.owns_group:
            dist.destroy_process_group()


def _train(cfg: TrainConfig, d: _Dist, device: torch.device, run_dir: Path, t_start: float,
           say: Any) -> dict[str, Any]:
    last_path, best_path = run_dir / LAST, run_dir / BEST
    ckpt = None
    ckpt_loaded = False
    if cfg.resume and last_path.is_file():
        ckpt = load_checkpoint(last_path)
        ckpt_loaded = True
        if "train_config" not in ckpt["extra"] or "progress" not in ckpt["extra"]:
            raise ConfigError(f"{last_path} is a model checkpoint without training state; "
                              "it cannot be resumed")
        _check_resume_config(ckpt["extra"]["train_config"], cfg)
    elif cfg.resume:
        say(f"no {last_path} yet: starting a new run")
    elif last_path.exists():
        raise ConfigError(f"{run_dir} already holds a run ({LAST}); pass resume=True (--resume) "
                          "to continue it, or choose another output folder")
    resolve_config(cfg.model)  # a bad model name fails before anything is written

    # Data. Every rank reads every folder; the sample order is shared (epoch_order).
    train_ds = CorridorDataset(cfg.data, augment=cfg.augment, seed=cfg.seed,
                               max_samples=cfg.max_train_samples,
                               cache_shards=max(2, cfg.shard_group))
    val_ds = (CorridorDataset(cfg.val_data, augment=False, seed=cfg.seed, cache_shards=2)
              if cfg.val_data else None)
    if d.main:
        run_dir.mkdir(parents=True, exist_ok=True)
        _atomic_write(run_dir / CONFIG_FILE, json.dumps(cfg.to_dict(), indent=2) + "\n")
    steps_per_epoch = len(train_ds) // (d.world * cfg.batch_size)
    if steps_per_epoch < 1:
        raise DatasetError(f"{len(train_ds)} training samples cannot fill one step of "
                           f"{d.world} x {cfg.batch_size} samples")
    total_steps = cfg.epochs * steps_per_epoch
    target_steps = min(total_steps, cfg.max_steps or total_steps)
    warmup = resolve_warmup(cfg, total_steps)

    # Model, optimiser, schedule. Same seed on every rank: identical initial weights.
    _seed_all(cfg.seed)
    model = build_model(cfg.model).to(device)
    if cfg.init_weights and ckpt is None:  # fine-tune: weights only, fresh optimiser and schedule
        from cprpn.models.checkpoint import load_model
        init = load_model(cfg.init_weights)
        if init.config != model.config:
            raise ConfigError(f"--init-weights {cfg.init_weights} holds a different model config "
                              f"than --model {cfg.model!r}; pass the matching --model")
        model.load_state_dict(init.state_dict())
        say(f"initialised from {cfg.init_weights}")
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, betas=cfg.betas, eps=cfg.eps,
                            weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, warmup, total_steps, cfg.schedule, cfg.min_lr_ratio))
    loss_fn = CompositeLoss(cfg.lambda_conn, cfg.lambda_topo, cfg.topo_every, cfg.use_conn,
                            cfg.use_topo, cfg.class_weight, cfg.conn_tau, cfg.topo_downsample,
                            topo_metric=cfg.topo_metric)
    _seed_all(cfg.seed + 1000 * d.rank)  # per-rank stream for drop-path etc.

    step, epoch, batch_in_epoch, elapsed_before = 0, 0, 0, 0.0
    history: list[dict[str, Any]] = []
    best: dict[str, float] | None = None
    if ckpt is not None:
        ex = ckpt["extra"]
        model.load_state_dict(ckpt["state_dict"])
        opt.load_state_dict(ex["optimizer"])
        sched.load_state_dict(ex["scheduler"])
        pos = ex["progress"]
        step, epoch, batch_in_epoch = pos["step"], pos["epoch"], pos["batch_in_epoch"]
        elapsed_before = float(pos["elapsed_s"])
        history = list(ex["history"])
        best = ex["best"]
        rngs = ex["rng"]
        if len(rngs) != d.world:
            say(f"checkpoint has RNG states of {len(rngs)} ranks, this run has {d.world}: "
                "rank streams are re-derived (the run stays valid but is no longer bit-exact)")
            _seed_all(cfg.seed + 1000 * d.rank + step)
        else:
            _set_rng_state(rngs[d.rank])
        if pos["steps_per_epoch"] != steps_per_epoch:
            raise ConfigError(f"{last_path} was trained with {pos['steps_per_epoch']} steps per "
                              f"epoch, this setup gives {steps_per_epoch}: the training data or "
                              "world size x batch size differ, so the position cannot be resumed")
        say(f"resumed {last_path} at step {step} (epoch {epoch}, batch {batch_in_epoch})")
        del ckpt
    n_params = sum(p.numel() for p in model.parameters())
    net: torch.nn.Module = model
    if d.active:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[d.local_rank] if device.type == "cuda" else None)
    n_val = 0 if val_ds is None else min(len(val_ds), cfg.max_val_samples or len(val_ds))
    say(f"device {device} x {d.world} process(es), {n_params / 1e6:.2f} M parameters; "
        f"{len(train_ds)} training samples, {steps_per_epoch} steps/epoch, {total_steps} steps "
        f"in {cfg.epochs} epochs (warm-up {warmup}); {n_val} validation samples")
    if val_ds is None:
        say("no validation data: best.pt will not be written")
    say(f"checkpoints in {run_dir}; resume with: cprpn train --out {run_dir} --resume")

    saved_step = step if ckpt_loaded else -1

    def save(path: Path, kind: str) -> None:
        """Collective: gathers every rank's RNG state, rank 0 writes ``path`` (atomic)."""
        nonlocal saved_step
        if kind == "last":
            saved_step = step
        rng = _rng_state()
        rngs = [None] * d.world if d.active else [rng]
        if d.active:
            dist.all_gather_object(rngs, rng)
        if not d.main:
            return
        if not all(torch.isfinite(p).all() for p in model.parameters()):
            raise CprpnError(f"weights became non-finite at step {step}; not overwriting {path}")
        extra = {
            "kind": kind,
            "train_config": cfg.to_dict(),
            "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "rng": rngs,
            "progress": {"step": step, "epoch": epoch, "batch_in_epoch": batch_in_epoch,
                         "elapsed_s": elapsed_before + (time.monotonic() - t_start),
                         "steps_per_epoch": steps_per_epoch, "total_steps": total_steps,
                         "world_size": d.world},
            "history": history,
            "best": best,
        }
        save_checkpoint(path, model, extra=extra)

    last_plot = -math.inf

    def flush_logs(plot: bool, force: bool = False) -> None:
        nonlocal last_plot
        if not d.main:
            return
        write_metrics(run_dir, history)
        every = cfg.plot_every_minutes
        if plot and every is not None and (force or time.monotonic() - last_plot >= 60 * every):
            plot_curves(history, run_dir / CURVES_PNG)
            last_plot = time.monotonic()

    def sync_buffers() -> None:
        # BatchNorm running statistics: DDP keeps rank 0's; make every rank use them.
        if d.active:
            for b in model.buffers():
                dist.broadcast(b, 0)

    def validate() -> None:
        nonlocal best
        if val_ds is None:
            return
        t0 = time.monotonic()
        sync_buffers()
        val = evaluate(model, val_ds, cfg, device, d)
        improved = _better(val, best)
        rec = {"kind": "val", "step": step, "epoch": epoch,
               "elapsed_s": round(elapsed_before + time.monotonic() - t_start, 2),
               **val, "best": improved}
        history.append(rec)
        if improved:
            best = {"step": step, **val}
            save(best_path, "best")
        say(f"val @ step {step}: conn {val['val_conn']:.4f}  IoU {val['val_iou']:.4f}  "
            f"region {val['val_region_px']:.0f} px  loss {val['val_loss']:.4f}  "
            f"({val['val_n']} samples, {time.monotonic() - t0:.1f} s)"
            + ("  [best]" if improved else ""))
        flush_logs(plot=True)

    from tqdm import tqdm

    bar = tqdm(total=target_steps, initial=step, disable=not (cfg.progress and d.main),
               dynamic_ncols=True, mininterval=1.0 if sys.stderr.isatty() else 30.0,
               desc="train", unit="step")
    window: dict[str, float] = {}
    win_steps, win_topo, win_time = 0, 0, 0.0
    last_ckpt_time = time.monotonic()
    stopped = "done"
    bad_in_row = 0
    speed = float("nan")
    use_amp = cfg.amp and device.type == "cuda"
    if ckpt_loaded:
        flush_logs(plot=False)  # drop records logged after the checkpoint by the stopped run
    net.train()
    with _StopFlag() as flag:
        while epoch < cfg.epochs and step < target_steps:
            train_ds.set_epoch(epoch)
            order = epoch_order(train_ds, cfg.seed, epoch, cfg.shard_group)
            n_batches = min(steps_per_epoch, batch_in_epoch + (target_steps - step))
            idx = rank_indices(order, batch_in_epoch, n_batches, cfg.batch_size, d.rank, d.world)
            loader = _loader(train_ds, idx, cfg.batch_size, cfg.num_workers,
                             cfg.seed * 100_003 + epoch, device.type == "cuda")
            stop_now = False
            t_step = time.monotonic()
            for batch in loader:
                x = batch["input"].to(device, non_blocking=True)
                y = batch["target"].to(device, non_blocking=True)
                free = batch["free"].to(device, non_blocking=True)
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_amp):
                    logits = net(x)  # (B, 2, H, W)
                total, parts = loss_fn(logits, y, step=step, free=free)
                bad = 0.0 if math.isfinite(parts["total"]) else 1.0
                finite = _all_max([bad], d, device)[0] == 0  # all ranks skip together
                opt.zero_grad(set_to_none=True)
                gn = None
                if finite:
                    total.backward()
                    # DDP has averaged the gradients, so every rank sees the same norm.
                    gn = float(torch.nn.utils.clip_grad_norm_(
                        model.parameters(), cfg.grad_clip if cfg.grad_clip > 0 else math.inf))
                    finite = math.isfinite(gn)
                if finite:
                    opt.step()
                    bad_in_row = 0
                else:
                    bad_in_row += 1
                    say(f"non-finite loss or gradient at step {step} (loss parts {parts}, "
                        f"grad norm {gn}); update skipped")
                    gn = None
                    if bad_in_row >= 20:
                        raise CprpnError(f"20 non-finite updates in a row at step {step}; "
                                         f"stopping (last good state: {last_path})")
                sched.step()
                step += 1
                batch_in_epoch += 1
                now = time.monotonic()
                win_time += now - t_step
                win_steps += 1
                for k, v in parts.items():
                    if k != "topo":
                        window[k] = window.get(k, 0.0) + v
                if "topo" in parts:
                    window["topo"] = window.get("topo", 0.0) + parts["topo"]
                    win_topo += 1
                if gn is not None:
                    window["grad_norm"] = window.get("grad_norm", 0.0) + gn
                bar.update(1)
                if step % cfg.log_every_steps == 0 or step == target_steps:
                    speed = win_steps / max(win_time, 1e-9)
                    rec = {"kind": "train", "step": step, "epoch": epoch,
                           "elapsed_s": round(elapsed_before + now - t_start, 2),
                           "lr": sched.get_last_lr()[0], "loss": window.get("total", 0) / win_steps,
                           "ce": window.get("ce", 0) / win_steps,
                           "conn": window["conn"] / win_steps if "conn" in window else None,
                           "topo": window["topo"] / win_topo if win_topo else None,
                           "grad_norm": (window["grad_norm"] / win_steps
                                         if "grad_norm" in window else None),
                           "steps_per_s": speed}
                    history.append(rec)
                    bar.set_postfix(loss=f"{rec['loss']:.4f}", sps=f"{speed:.2f}")
                    flush_logs(plot=False)
                    window, win_steps, win_topo, win_time = {}, 0, 0, 0.0
                # One collective per step: stop / checkpoint decisions agree on all ranks.
                minutes = (now - t_start) / 60
                sig, over_time, ckpt_due = _all_max(
                    [1.0 if flag.signum is not None else 0.0,
                     1.0 if cfg.max_minutes is not None and minutes >= cfg.max_minutes else 0.0,
                     1.0 if cfg.checkpoint_every_minutes and
                     now - last_ckpt_time >= 60 * cfg.checkpoint_every_minutes else 0.0],
                    d, device)
                if sig:
                    stopped, stop_now = "signal", True
                elif over_time:
                    stopped, stop_now = "max_minutes", True
                elif step >= target_steps and step < total_steps:
                    stopped, stop_now = "max_steps", True
                epoch_done = batch_in_epoch >= steps_per_epoch
                if cfg.val_every_steps and step % cfg.val_every_steps == 0 and not epoch_done:
                    validate()
                due = ckpt_due or step % cfg.checkpoint_every_steps == 0
                if not epoch_done and (stop_now or due):
                    save(last_path, "last")
                    last_ckpt_time = time.monotonic()
                if stop_now or epoch_done:
                    break
                t_step = time.monotonic()
            if batch_in_epoch >= steps_per_epoch:
                epoch += 1
                batch_in_epoch = 0
                validate()
                save(last_path, "last")
                last_ckpt_time = time.monotonic()
            if stop_now:
                break
    bar.close()
    if stopped == "done" and step < total_steps:  # the loop ended on max_steps at an epoch end
        stopped = "max_steps"
    if saved_step != step:
        save(last_path, "last")
    flush_logs(plot=True, force=True)
    sync_buffers()
    shas = [params_sha1(model)]
    if d.active:
        shas = [None] * d.world
        dist.all_gather_object(shas, params_sha1(model))
    summary = {
        "run_dir": str(run_dir), "stopped": stopped, "step": step, "epoch": epoch,
        "batch_in_epoch": batch_in_epoch, "total_steps": total_steps,
        "steps_per_epoch": steps_per_epoch, "world_size": d.world, "device": str(device),
        "steps_per_s": speed, "best": best,
        "last_val": next((r for r in reversed(history) if r["kind"] == "val"), None),
        "elapsed_s": round(time.monotonic() - t_start, 2),
        "last_checkpoint": str(last_path),
        "best_checkpoint": str(best_path) if best_path.exists() else None,
        "rank_params_sha1": shas,
        "signal": flag.signum,
    }
    if d.main:
        _atomic_write(run_dir / SUMMARY, json.dumps(summary, indent=2) + "\n")
        verb = {"done": "finished", "max_steps": "reached max_steps",
                "max_minutes": "reached max_minutes", "signal": "interrupted"}[stopped]
        say(f"{verb} at step {step}/{total_steps}; last checkpoint {last_path}"
            + (f", best {best_path} (conn {best['val_conn']:.4f} at step {best['step']})"
               if best else ""))
        if step < total_steps:
            say(f"resume with: cprpn train --out {run_dir} --resume")
    return summary

