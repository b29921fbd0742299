"""A run's resumable state: checkpoints, RNG streams, and the stop flag for SIGINT/SIGTERM.

Exact resume. Besides the model, optimiser and scheduler, every checkpoint stores the run's
position (step, epoch, batch in the epoch), its history and best metrics, and the
python/numpy/torch RNG states of every rank. With the sample order and augmentation pure
functions of (seed, epoch, item) (see ``cprpn.train.sampling``), resuming continues with the
very next batch and, with ``num_workers`` and thread count unchanged, reproduces the
uninterrupted run's weights bit for bit.

Both checkpoints are ordinary ``cprpn.models.checkpoint`` files (training state in ``extra``),
so ``load_model(run / "best.pt")`` gives the network for inference directly.
"""
from __future__ import annotations

import hashlib
import random
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cprpn.errors import ConfigError, CprpnError
from cprpn.models.checkpoint import load_checkpoint, save_checkpoint
from cprpn.train.config import LAST, TrainConfig, check_resume_config
from cprpn.train.distributed import Dist, gather_objects

Say = Callable[[str], None]


# --- RNG streams ---------------------------------------------------------------------------------

def rng_state() -> dict[str, Any]:
    """This process's python, numpy, torch (and CUDA, once initialised) RNG states, as tensors
    and plain values that ``torch.load(weights_only=True)`` reads back."""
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


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what ``rng_state`` saved."""
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state({"bit_generator": n["bit_generator"],
                         "state": {"key": n["key"].numpy().astype(np.uint32), "pos": n["pos"]},
                         "has_gauss": n["has_gauss"], "gauss": n["gauss"]})
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(state["cuda"])


def seed_all(seed: int) -> None:
    """Seed the python, numpy and torch global RNGs."""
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


# --- checkpoints ---------------------------------------------------------------------------------

@dataclass
class RunState:
    """Where a run stands and what it has seen: the part of a checkpoint beyond the tensors."""

    step: int = 0  # optimiser steps done (skipped non-finite updates count)
    epoch: int = 0  # current epoch
    batch_in_epoch: int = 0  # global batches of the current epoch done
    elapsed_before: float = 0.0  # seconds spent by earlier invocations of this run
    history: list[dict[str, Any]] = field(default_factory=list)  # train and val records
    best: dict[str, Any] | None = None  # the best validation record (with its step)
    train_s: float = 0.0  # wall seconds of training steps, every invocation (batch + update;
    #   validation, checkpoints and evaluations excluded): the protocol's clock
    cpu_s: float = 0.0  # process CPU seconds over the same steps (rank 0's)
    samples: int = 0  # training samples seen (all ranks)


def open_run(cfg: TrainConfig, run_dir: Path, say: Say) -> dict[str, Any] | None:
    """The checkpoint to resume from, or None for a new run.

    Refuses to start over an existing run unless asked to resume, and to resume a checkpoint
    without training state or under a config that changes the maths (ConfigError).
    """
    last_path = run_dir / LAST
    if cfg.resume and last_path.is_file():
        ckpt = load_checkpoint(last_path)
        if "train_config" not in ckpt["extra"] or "progress" not in ckpt["extra"]:
            raise ConfigError(f"{last_path} is a model checkpoint without training state; "
                              "it cannot be resumed")
        check_resume_config(ckpt["extra"]["train_config"], cfg)
        return ckpt
    if cfg.resume:
        say(f"no {last_path} yet: starting a new run")
    elif last_path.exists():
        raise ConfigError(f"{run_dir} already holds a run ({LAST}); pass resume=True (--resume) "
                          "to continue it, or choose another output folder")
    return None


@dataclass
class Checkpointer:
    """Writes and restores the training state of one run's model, optimiser and scheduler."""

    cfg: TrainConfig
    d: Dist
    model: torch.nn.Module  # the bare model (not the DDP wrapper)
    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LRScheduler
    steps_per_epoch: int
    total_steps: int

    def save(self, path: Path, kind: str, state: RunState, elapsed_s: float) -> None:
        """Collective: gathers every rank's RNG state, rank 0 writes ``path`` (atomically).

        Non-finite weights raise instead of overwriting a good checkpoint.
        """
        rngs = gather_objects(rng_state(), self.d)
        if not self.d.main:
            return
        if not all(torch.isfinite(p).all() for p in self.model.parameters()):
            raise CprpnError(f"weights became non-finite at step {state.step}; "
                             f"not overwriting {path}")
        extra = {
            "kind": kind,
            "train_config": self.cfg.to_dict(),
            "optimizer": self.opt.state_dict(),
            "scheduler": self.sched.state_dict(),
            "rng": rngs,
            "progress": {"step": state.step, "epoch": state.epoch,
                         "batch_in_epoch": state.batch_in_epoch, "elapsed_s": elapsed_s,
                         "train_s": state.train_s, "cpu_s": state.cpu_s, "samples": state.samples,
                         "steps_per_epoch": self.steps_per_epoch,
                         "total_steps": self.total_steps, "world_size": self.d.world},
            "history": state.history,
            "best": state.best,
        }
        save_checkpoint(path, self.model, extra=extra)

    def restore(self, ckpt: dict[str, Any], source: Path, say: Say) -> RunState:
        """Load ``ckpt`` (read from ``source``) into the model, optimiser, scheduler and RNGs.

        A different world size keeps the run valid but re-derives the rank RNG streams; a
        different number of steps per epoch cannot be resumed (ConfigError).
        """
        ex = ckpt["extra"]
        self.model.load_state_dict(ckpt["state_dict"])
        self.opt.load_state_dict(ex["optimizer"])
        self.sched.load_state_dict(ex["scheduler"])
        pos = ex["progress"]
        # checkpoints from before the training clock: their whole elapsed time, every sample
        state = RunState(pos["step"], pos["epoch"], pos["batch_in_epoch"],
                         float(pos["elapsed_s"]), list(ex["history"]), ex["best"],
                         train_s=float(pos.get("train_s", pos["elapsed_s"])),
                         cpu_s=float(pos.get("cpu_s", 0.0)),
                         samples=int(pos.get("samples", pos["step"] * self.cfg.batch_size
                                             * pos.get("world_size", 1))))
        rngs, d = ex["rng"], self.d
        if len(rngs) != d.world:
            say(f"checkpoint has RNG states of {len(rngs)} ranks, this run has {d.world}: "
                "rank streams are re-derived (the run stays valid but is no longer bit-exact)")
            seed_all(self.cfg.seed + 1000 * d.rank + state.step)
        else:
            set_rng_state(rngs[d.rank])
        if pos["steps_per_epoch"] != self.steps_per_epoch:
            raise ConfigError(f"{source} was trained with {pos['steps_per_epoch']} steps per "
                              f"epoch, this setup gives {self.steps_per_epoch}: the training "
                              "data or world size x batch size differ, so the position cannot "
                              "be resumed")
        say(f"resumed {source} at step {state.step} (epoch {state.epoch}, "
            f"batch {state.batch_in_epoch})")
        return state


# --- stopping ------------------------------------------------------------------------------------

class StopFlag:
    """SIGINT/SIGTERM handler: the first signal asks for a clean stop, a second SIGINT aborts.

    Installed only in the main thread (Python delivers signals there); the previous handlers
    come back on exit.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopFlag:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum: int, _frame: Any) -> None:
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum
        print(f"\n[train] {signal.Signals(signum).name}: stopping after this step and saving "
              f"{LAST} (Ctrl-C again to abort without saving)", file=sys.stderr, flush=True)

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
