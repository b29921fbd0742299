"""One training loop for every baseline family (``cprpn train-baseline NAME``).

Why one loop: the fairness rule of Table I is "same data, same view, same budget", so every
baseline reads the same ``CorridorDataset`` view (240² at ~0.1 m/px, dihedral and scale
augmentation) and stops on the same clock. A family plugs in through its module
(:mod:`cprpn.baselines.checkpoint` ``FAMILIES``): ``build_model``, ``training_loss``,
``NEEDS_PATH`` and an optional ``TRAIN_RECIPE`` (optimizer, lr, betas, eps, schedule, warm-up,
batch size: the family's published recipe, shrunk where the budget demands; see its docstring).

A run folder holds ``config.json`` (this config), ``last.pt`` (weights, optimiser, scheduler,
RNG states, position: resuming continues with the very next batch and, with the same thread
count, reproduces the uninterrupted run bit for bit), ``log.jsonl`` (one record per log window
and per validation) and ``summary.json``. ``--max-minutes`` is the run's total training budget
(wall minutes of training steps, validation excluded; resumes add up), and checkpoints record
minutes, CPU minutes, steps and samples seen, so the budget is stated beside every result. A
step's clock runs from the end of the previous step: loading its batch counts; logging,
validation, checkpoints and evaluations do not.

The budgeted protocol (:mod:`cprpn.train.curve`): ``eval_at`` (``--eval-at 7,15,30,45``)
evaluates the model at those training minutes on the fixed validation problems (UNet/MPT: in-mask
success of the masked RRT* planner; MPNet: neural-only success) and appends each evaluation to
``curve.jsonl``; a mark already recorded is not evaluated again on resume, last.pt is written
after each. ``plateau_from`` (``--plateau-from 30``) ends the run early on a plateau of that
metric (:func:`cprpn.train.curve.protocol_stop`); a finished run is evaluated once more at its
end unless its last evaluation was at that step. ``summary.json`` says why it stopped
(``stopped``, ``stop_note``, ``finished``); resuming a finished run trains nothing.
:func:`export_run` writes the shippable checkpoint (``cprpn export-baseline RUN OUT.pt``).
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from cprpn.baselines.checkpoint import (
    DEFAULT_PLANNING,
    family_module,
    resolve_config,
    save_baseline,
)
from cprpn.errors import ConfigError, WeightsError
from cprpn.fsutil import atomic_open, atomic_write, atomic_write_json
from cprpn.planning.predictor import trained_resolution_m
from cprpn.strict import strict_from_dict
from cprpn.train.curve import BUDGET, FAMILY_METHOD, EvalProtocol, RunCurve, parse_marks
from cprpn.train.sampling import _ListSampler, epoch_order, rank_indices
from cprpn.train.schedule import lr_factor
from cprpn.train.state import StopFlag, rng_state, seed_all, set_rng_state

RUN_FORMAT = "cprpn-baseline-run"
CONFIG_FILE, LAST, LOG, SUMMARY = "config.json", "last.pt", "log.jsonl", "summary.json"
# what a family without TRAIN_RECIPE gets (Adam at a common rate, constant)
DEFAULT_RECIPE = {"optimizer": "adam", "lr": 1e-4, "betas": (0.9, 0.999), "eps": 1e-8,
                  "schedule": "constant", "warmup_steps": 0, "batch_size": 8}
_RUN_CONTROL = {"data", "val_data", "out", "max_minutes", "max_steps", "threads", "workers",
                "checkpoint_minutes", "log_every", "max_val_samples", "resume", "eval_at",
                "eval_problems", "eval_size_px", "eval_time_limit_s", "plateau_from", "plateau_gain"}
# stop reasons after which the run is over (a signal or nothing else leaves it to be resumed)
FINISHED = ("max_minutes", "max_steps", "plateau")
Say = Callable[[str], None]


@dataclass
class BaselineTrainConfig:
    """One baseline training run. ``None`` fields take the family's recipe."""

    name: str                                           # family: unet | mpt | mpnet
    data: list[str] = field(default_factory=list)       # training dataset folder(s)
    out: str = ""                                       # run folder
    val_data: list[str] = field(default_factory=list)   # validation folder(s) (loss only)
    max_minutes: float = 60.0       # total training budget of the run (wall minutes, resumes add up)
    max_steps: int | None = None    # total optimiser steps cap (also the length of a cosine schedule)
    batch_size: int | None = None   # samples per step (None: recipe)
    lr: float | None = None         # peak learning rate (None: recipe)
    seed: int = 0                   # sample order, augmentation, init, dropout, negatives
    threads: int | None = None      # torch intra-op threads (None: torch's)
    workers: int = 0                # DataLoader worker processes
    model: dict = field(default_factory=dict)   # overrides of the family's DEFAULT_CONFIG
    net_scale: tuple[float, float] = (2.0, 2.75)  # the view (as CP-RPN trains): k ~ U[lo, hi]
    net_size: int = 240             # views padded/cropped to this side
    checkpoint_minutes: float = 5.0  # write last.pt at least this often (and at the end)
    log_every: int = 10             # steps per train log record
    max_val_samples: int = 64       # validation samples at each checkpoint
    resume: bool = False            # continue ``out`` from last.pt
    # the budgeted protocol (cprpn.train.curve): evaluations at these training minutes, ...
    eval_at: list[float] = field(default_factory=list)
    eval_problems: int = 50         # ... on the first N validation problems
    eval_size_px: int = 480         # ... of this side
    eval_time_limit_s: float = 2.0  # ... each planned under this limit
    plateau_from: float | None = None  # stop on a plateau of the metric from this minute on
    plateau_gain: float = 1.0       # (points: less gain between each of the last two pairs)

    def __post_init__(self) -> None:
        family_module(self.name)
        self.data, self.val_data = [str(d) for d in self.data], [str(d) for d in self.val_data]
        self.net_scale = tuple(float(v) for v in self.net_scale)
        for key, low in (("max_minutes", 0.0), ("checkpoint_minutes", 0.0)):
            if not getattr(self, key) > low:
                raise ConfigError(f"{key} must be > {low}, got {getattr(self, key)}")
        for key in ("max_steps", "batch_size", "threads"):
            v = getattr(self, key)
            if v is not None and (not isinstance(v, int) or v < 1):
                raise ConfigError(f"{key} must be a positive integer, got {v!r}")
        if self.lr is not None and not self.lr > 0:
            raise ConfigError(f"lr must be > 0, got {self.lr}")
        self.eval_at = parse_marks(self.eval_at)
        self.protocol()  # checks the protocol's fields

    def protocol(self) -> EvalProtocol:
        """The run's evaluation marks and stop rule (budget: ``max_minutes``)."""
        return EvalProtocol(tuple(self.eval_at), self.eval_problems, self.eval_size_px,
                            self.eval_time_limit_s, self.plateau_from, self.plateau_gain,
                            self.max_minutes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> BaselineTrainConfig:
        return strict_from_dict(cls, d, "baseline train config")


def recipe_of(cfg: BaselineTrainConfig) -> dict:
    """The family's recipe with the config's overrides (batch size, lr)."""
    r = {**DEFAULT_RECIPE, **getattr(family_module(cfg.name), "TRAIN_RECIPE", {})}
    if cfg.batch_size is not None:
        r["batch_size"] = cfg.batch_size
    if cfg.lr is not None:
        r["lr"] = cfg.lr
    if r["schedule"] == "cosine" and cfg.max_steps is None:
        raise ConfigError(f"the {cfg.name} recipe decays by cosine over the run: give --max-steps")
    return r


def make_optimizer(model: torch.nn.Module, recipe: dict) -> torch.optim.Optimizer:
    if recipe["optimizer"] == "adam":
        return torch.optim.Adam(model.parameters(), lr=recipe["lr"], betas=tuple(recipe["betas"]),
                                eps=recipe["eps"])
    if recipe["optimizer"] == "adagrad":
        return torch.optim.Adagrad(model.parameters(), lr=recipe["lr"])
    raise ConfigError(f"unknown optimizer {recipe['optimizer']!r} in the {recipe} recipe")


@dataclass
class Progress:
    """Where the run stands; saved in every checkpoint."""

    step: int = 0
    epoch: int = 0
    batch_in_epoch: int = 0
    samples: int = 0
    train_s: float = 0.0   # wall seconds of training steps (the budget)
    cpu_s: float = 0.0     # process CPU seconds over the same steps
    wall_s: float = 0.0    # wall seconds of the run's invocations, evaluations included


class BaselineTrainer:
    """Named phases: :meth:`setup` (data, model, optimiser, resume), :meth:`run` (steps,
    logging, checkpoints, stop), :meth:`save` / :meth:`validate`."""

    def __init__(self, cfg: BaselineTrainConfig, say: Say = print) -> None:
        self.cfg, self.say = cfg, say
        self.run_dir = Path(cfg.out)
        self.module = family_module(cfg.name)
        self.recipe = recipe_of(cfg)
        self.batch = int(self.recipe["batch_size"])
        self.curve: RunCurve | None = None
        self.t_invocation, self.wall_before, self.saved_step = time.perf_counter(), 0.0, -1

    # -- setup --------------------------------------------------------------------------------
    def setup(self) -> None:
        from cprpn.data.store import CorridorDataset

        cfg = self.cfg
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        if not cfg.data:
            raise ConfigError("no training data given (--data)")
        view = {"net_scale": cfg.net_scale, "net_size": cfg.net_size, "with_path": self.module.NEEDS_PATH}
        self.train_ds = CorridorDataset(cfg.data, augment=True, seed=cfg.seed, **view)
        self.val_ds = CorridorDataset(cfg.val_data, augment=False, seed=cfg.seed, **view) \
            if cfg.val_data else None
        self.steps_per_epoch = math.ceil(len(self.train_ds) / self.batch)
        seed_all(cfg.seed)
        self.model_config = resolve_config(self.module.DEFAULT_CONFIG, cfg.model, cfg.name)
        self.model = self.module.build_model(self.model_config)
        self.opt = make_optimizer(self.model, self.recipe)
        warmup, total = int(self.recipe["warmup_steps"]), int(cfg.max_steps or 1)
        schedule = self.recipe["schedule"]
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.opt, lambda s: lr_factor(s, warmup, total, schedule, 0.0))
        self.pos = Progress()
        self.history: list[dict] = []
        last = self.run_dir / LAST
        if last.exists() and not cfg.resume:
            raise ConfigError(f"{self.run_dir} already holds a run ({LAST}); pass --resume to "
                              "continue it, or choose another --out")
        if cfg.resume and last.is_file():
            self.restore(last)
        atomic_write_json(self.run_dir / CONFIG_FILE, cfg.to_dict())
        self.saved_step = self.pos.step if last.is_file() else -1
        self.t_invocation, self.wall_before = time.perf_counter(), self.pos.wall_s
        protocol = cfg.protocol()
        self.curve = RunCurve(self.run_dir, FAMILY_METHOD[cfg.name], protocol,
                              trained_resolution_m(cfg.net_scale), self.say) if protocol.active else None

    def restore(self, path: Path) -> None:
        ck = read_run(path)
        saved = BaselineTrainConfig.from_dict(ck["train_config"]).to_dict()
        changed = sorted(k for k, v in self.cfg.to_dict().items()
                         if k not in _RUN_CONTROL and saved[k] != v)
        if changed:
            raise ConfigError(f"cannot resume {path} with other values of {changed}; only run "
                              f"control may change ({', '.join(sorted(_RUN_CONTROL))})")
        self.model.load_state_dict(ck["state_dict"])
        self.opt.load_state_dict(ck["optimizer"])
        self.sched.load_state_dict(ck["scheduler"])
        progress = dict(ck["progress"])
        if progress.pop("steps_per_epoch") != self.steps_per_epoch:
            raise ConfigError(f"{path}: the training data changed size; the position cannot be resumed")
        self.pos = Progress(**progress)
        self.history = list(ck["history"])
        set_rng_state(ck["rng"])
        self.say(f"[{self.cfg.name}] resumed at step {self.pos.step} ({self.pos.train_s / 60:.1f} min)")

    # -- the loop -----------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Train until the budget, the step cap, a plateau or a signal; returns the summary."""
        cfg, pos = self.cfg, self.pos
        self.model.train()
        stopped, window = None, []
        last_ckpt = time.perf_counter()
        with StopFlag() as flag:
            while stopped is None:
                stopped = self._why_stop(flag)
                if stopped:
                    break
                self.train_ds.set_epoch(pos.epoch)
                order = epoch_order(self.train_ds, cfg.seed, pos.epoch, 2)
                idx = rank_indices(order, pos.batch_in_epoch, self.steps_per_epoch, self.batch, 0, 1)
                loader = DataLoader(self.train_ds, batch_size=self.batch, sampler=_ListSampler(idx),
                                    collate_fn=list, num_workers=cfg.workers,
                                    generator=torch.Generator().manual_seed(cfg.seed))
                t0, c0 = time.perf_counter(), time.process_time()  # a step's clock: batch + update
                for items in loader:
                    parts = self.step(items)
                    pos.train_s += time.perf_counter() - t0
                    pos.cpu_s += time.process_time() - c0
                    window.append(parts)
                    if len(window) >= cfg.log_every:
                        self._log_train(window)
                        window = []
                    if self._evaluate_due():
                        last_ckpt = time.perf_counter()
                    elif time.perf_counter() - last_ckpt >= 60 * cfg.checkpoint_minutes:
                        self.save("periodic")
                        last_ckpt = time.perf_counter()
                    stopped = self._why_stop(flag)
                    if stopped:
                        break
                    t0, c0 = time.perf_counter(), time.process_time()
                else:
                    pos.epoch, pos.batch_in_epoch = pos.epoch + 1, 0
        if window:
            self._log_train(window)
        if self.curve is not None and stopped in FINISHED and self.curve.last_step() != pos.step:
            self.curve.evaluate(self.model, "end", self._position())
        if pos.step != self.saved_step or not (self.run_dir / LAST).is_file():
            self.save("final")
        note = self.curve.note(stopped, pos.train_s / 60) if self.curve is not None else stopped
        summary = {"stopped": stopped, "finished": stopped in FINISHED, "stop_note": note,
                   "signal": flag.signum, "step": pos.step,
                   "samples_seen": pos.samples, "minutes": pos.train_s / 60,
                   "cpu_minutes": pos.cpu_s / 60, "wall_minutes": self._wall_s() / 60,
                   "last_val": next((r for r in reversed(self.history) if r["kind"] == "val"), None),
                   **(self.curve.summary() if self.curve is not None else {})}
        atomic_write_json(self.run_dir / SUMMARY, summary)
        self.say(f"[{cfg.name}] stopped ({note}) at step {pos.step}, {pos.samples} samples, "
                 f"{pos.train_s / 60:.1f} min; {self.run_dir / LAST}")
        return summary

    def _wall_s(self) -> float:
        return self.wall_before + time.perf_counter() - self.t_invocation

    def _position(self) -> dict[str, Any]:
        pos = self.pos
        return {"minutes": pos.train_s / 60, "steps": pos.step, "samples": pos.samples,
                "cpu_s": round(pos.cpu_s, 2), "wall_s": round(self._wall_s(), 2)}

    def _evaluate_due(self) -> bool:
        """Evaluate at the marks reached (once for all of them), then write last.pt; True when
        it did."""
        due = self.curve.due(self.pos.train_s / 60) if self.curve is not None else []
        if not due:
            return False
        self.curve.evaluate(self.model, "mark", self._position(), due)
        self.save("mark")
        return True

    def step(self, items: list[dict]) -> dict[str, float]:
        """One optimiser step; the loss's randomness (negatives) is a pure function of the step."""
        pos = self.pos
        rng = np.random.default_rng([self.cfg.seed, pos.step])
        loss, parts = self.module.training_loss(self.model, items, rng)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self.sched.step()
        pos.step += 1
        pos.batch_in_epoch += 1
        pos.samples += len(items)
        return {"loss": float(loss.detach()), **parts}

    def _why_stop(self, flag: StopFlag) -> str | None:
        if flag.signum is not None:
            return "signal"
        if self.cfg.max_steps is not None and self.pos.step >= self.cfg.max_steps:
            return "max_steps"
        if self.pos.train_s >= 60 * self.cfg.max_minutes:
            return "max_minutes"
        if self.curve is not None:
            why = self.curve.stop(self.pos.train_s / 60)
            return "max_minutes" if why == BUDGET else why
        return None

    def _log_train(self, window: list[dict]) -> None:
        keys = window[0].keys()
        rec = {"kind": "train", "step": self.pos.step, "epoch": self.pos.epoch,
               "minutes": self.pos.train_s / 60, "samples": self.pos.samples,
               "lr": self.sched.get_last_lr()[0],
               **{k: float(np.mean([w[k] for w in window])) for k in keys}}
        self.history.append(rec)
        self._write_log()

    @torch.no_grad()
    def validate(self) -> dict | None:
        """Mean loss on the first ``max_val_samples`` validation items (fixed negatives)."""
        if self.val_ds is None:
            return None
        n = min(len(self.val_ds), self.cfg.max_val_samples)
        self.model.eval()
        try:  # per-batch values, as the training log records them
            batches = [self.module.training_loss(
                self.model, [self.val_ds[i] for i in range(b, min(b + self.batch, n))],
                np.random.default_rng([self.cfg.seed, 2**31, b])) for b in range(0, n, self.batch)]
        finally:
            self.model.train()
        rows = [{"loss": float(loss), **parts} for loss, parts in batches]
        rec = {"kind": "val", "step": self.pos.step, "minutes": self.pos.train_s / 60,
               **{f"val_{k}": float(np.mean([r[k] for r in rows])) for k in (rows[0] if rows else {})},
               "val_n": n}
        self.history.append(rec)
        return rec

    def _write_log(self) -> None:
        atomic_write(self.run_dir / LOG, "".join(json.dumps(r) + "\n" for r in self.history))

    def save(self, kind: str) -> None:
        """Validate (if a validation set is given), then write last.pt atomically."""
        self.validate()
        self._write_log()
        payload = {
            "format": RUN_FORMAT, "version": 1, "kind": kind, "name": self.cfg.name,
            "config": self.model_config, "train_config": self.cfg.to_dict(),
            "recipe": {k: list(v) if isinstance(v, tuple) else v for k, v in self.recipe.items()},
            "state_dict": {k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()},
            "optimizer": self.opt.state_dict(), "scheduler": self.sched.state_dict(),
            "rng": rng_state(),
            "progress": {**dataclasses.asdict(self.pos), "wall_s": self._wall_s(),
                         "steps_per_epoch": self.steps_per_epoch},
            "history": self.history,
        }
        with atomic_open(self.run_dir / LAST) as fh:
            torch.save(payload, fh)
        self.saved_step = self.pos.step


def read_run(path: str | Path) -> dict:
    """A run's last.pt (WeightsError with one line when it is not one)."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"no training checkpoint at {path}")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:
        raise WeightsError(f"{path} is not a baseline training checkpoint (corrupt or truncated)") from None
    if not isinstance(ck, dict) or ck.get("format") != RUN_FORMAT:
        raise WeightsError(f"{path} is not a baseline training checkpoint")
    return ck


def train_baseline(cfg: BaselineTrainConfig, say: Say = print) -> dict[str, Any]:
    """Train (or resume) one baseline run; returns the summary (see :class:`BaselineTrainer`)."""
    trainer = BaselineTrainer(cfg, say)
    trainer.setup()
    return trainer.run()


def export_run(run: str | Path, out: str | Path) -> Path:
    """The shippable checkpoint of a run: weights, config, the view it was trained on and the
    budget it used (minutes, CPU minutes, steps, samples seen, data folders)."""
    run = Path(run)
    ck = read_run(run / LAST if run.is_dir() else run)
    tc, pos = ck["train_config"], ck["progress"]
    model = family_module(ck["name"]).build_model(ck["config"])
    model.load_state_dict(ck["state_dict"])
    val = next((r for r in reversed(ck["history"]) if r["kind"] == "val"), None)
    train = {"minutes": pos["train_s"] / 60, "cpu_minutes": pos["cpu_s"] / 60,
             "steps": pos["step"], "samples_seen": pos["samples"],
             "epochs": pos["step"] / max(pos["steps_per_epoch"], 1), "data": tc["data"],
             "val_data": tc["val_data"], "seed": tc["seed"], "net_scale": list(tc["net_scale"]),
             "net_size": tc["net_size"], "recipe": ck["recipe"], "last_val": val,
             "threads": tc["threads"], "torch": str(torch.__version__)}
    planning = {**DEFAULT_PLANNING, "resolution_m": trained_resolution_m(tc["net_scale"])}
    save_baseline(out, ck["name"], ck["config"], model, extra={"planning": planning, "train": train})
    return Path(out)
