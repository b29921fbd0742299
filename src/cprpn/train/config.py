"""The training run's configuration and its folder layout.

``TrainConfig`` is strict (unknown keys raise, values are checked once, here) and is saved as
``config.json`` in the run folder, so a resume rebuilds exactly the same run; only the
``OPERATIONAL`` fields, which do not change the maths, may differ on resume.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cprpn.errors import ConfigError
from cprpn.strict import strict_from_dict

# The run folder (TrainConfig.out): one home for every file name the trainer writes.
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
    warmup_steps: int | None = None  # linear warm-up; None = resolve_warmup's rule
    # (min(3200, 5 % of all steps), see cprpn.train.schedule)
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
    # --- distillation: a trained network's corridor probabilities as soft targets, beside the
    # ground truth (a small student learns the teacher's region boundaries, not only the masks)
    teacher: str | None = None  # teacher checkpoint (e.g. the shipped weights); None = off
    lambda_distill: float = 1.0  # weight of the distillation term
    distill_temperature: float = 1.0  # both networks' logits divided by T (the term x T^2)
    # --- data pipeline
    augment: bool = True  # random flips / quarter turns (dihedral), drawn per (seed, epoch, item)
    net_scale: list[float] | None = None  # [lo, hi]: show samples downsampled by k ~ U[lo, hi]
    #   (validation: k = lo), as the predictor shows maps (cprpn.data.rescale); None = native
    net_size: int | None = None  # side the downsampled views are padded/cropped to (with net_scale)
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
    max_train_minutes: float | None = None  # stop once the run's training steps took this many
    #   wall minutes in total (resumes add up; validation, checkpoints, evaluations excluded)
    resume: bool = False  # continue from out/last.pt (starts fresh if there is none)
    progress: bool = True  # tqdm progress bar on rank 0
    # --- the budgeted protocol (cprpn.train.curve): evaluations at these training minutes ...
    eval_at: list[float] | None = None
    eval_problems: int = 50  # ... on the first N validation problems (rung 0, region size)
    eval_size_px: int = 480  # ... of this side
    eval_time_limit_s: float = 2.0  # ... each planned under this limit
    plateau_from: float | None = None  # stop on a plateau of rung 0 from this training minute on
    plateau_gain: float = 1.0  # (points: less gain between each of the last two pairs)

    # Fields that may differ between a run and its resumption (they do not change the maths).
    OPERATIONAL = ("out", "resume", "num_workers", "threads", "device", "checkpoint_every_steps",
                   "checkpoint_every_minutes", "log_every_steps", "max_steps", "max_minutes",
                   "progress", "data", "val_data", "plot_every_minutes", "max_train_minutes",
                   "eval_at", "eval_problems", "eval_size_px", "eval_time_limit_s",
                   "plateau_from", "plateau_gain")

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
        if self.net_scale is not None:
            self.net_scale = [float(v) for v in self.net_scale]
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
        need(self.lambda_distill >= 0 and math.isfinite(self.lambda_distill)
             and self.distill_temperature > 0 and math.isfinite(self.distill_temperature),
             f"lambda_distill must be >= 0 and distill_temperature > 0, got "
             f"{self.lambda_distill}, {self.distill_temperature}")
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
        need(self.max_train_minutes is None or self.max_train_minutes > 0,
             f"max_train_minutes must be > 0, got {self.max_train_minutes}")
        from cprpn.train.curve import parse_marks

        self.eval_at = parse_marks(self.eval_at) or None
        self.protocol()  # checks the protocol's fields (ConfigError)
        need(isinstance(self.model, (str, dict)), "model must be a config name or a dict")
        need(self.net_scale is None or (len(self.net_scale) == 2 and 1 <= self.net_scale[0] <= self.net_scale[1]
                                        and self.net_size is not None and self.net_size >= 32),
             f"net_scale needs [lo, hi] with 1 <= lo <= hi and net_size >= 32, got {self.net_scale}, {self.net_size}")

    def protocol(self):
        """The run's evaluation marks and stop rule (:class:`cprpn.train.curve.EvalProtocol`;
        budget: ``max_train_minutes``)."""
        from cprpn.train.curve import EvalProtocol

        return EvalProtocol(tuple(self.eval_at or ()), self.eval_problems, self.eval_size_px,
                            self.eval_time_limit_s, self.plateau_from, self.plateau_gain,
                            self.max_train_minutes)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (what config.json and the checkpoint store)."""
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Build from a dict; unknown keys raise ConfigError instead of being ignored."""
        return strict_from_dict(cls, d, "train config")

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with ``changes`` applied, checked like a new config."""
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


def check_resume_config(saved: dict[str, Any], cfg: TrainConfig) -> None:
    """Refuse to resume a run under a setup that changes its maths (ConfigError names the
    fields), so a resumed run is the same run."""
    now = cfg.to_dict()
    diff = [k for k in now if k not in TrainConfig.OPERATIONAL and saved.get(k) != now[k]]
    if diff:
        detail = "; ".join(f"{k}: run has {saved.get(k)!r}, given {now[k]!r}" for k in diff)
        raise ConfigError(f"cannot resume with a different setup ({detail}); only "
                          f"{', '.join(TrainConfig.OPERATIONAL)} may change on resume")
