"""The training loop: ``train(cfg)`` sets up the process, ``Trainer`` runs the named phases.

Phases, in order: open the run folder (new or resume), build the data, build the model,
optimiser and schedule, restore the checkpoint, then train epoch by epoch and finish with a
last checkpoint, the curves and ``summary.json``.

Stopping. SIGINT/SIGTERM set a flag; the current step finishes, ``last.pt`` is written and
``train`` returns (a second SIGINT aborts at once). ``max_minutes`` and ``max_steps`` stop the
same way. In DDP all ranks agree on every stop/checkpoint decision through one all-reduce per
step, so they never diverge; only rank 0 writes files, and validation is sharded over ranks.

The budgeted protocol (:mod:`cprpn.train.curve`). ``max_train_minutes`` is the run's
total of training-step minutes (a step's clock runs from the end of the previous one: loading
its batch counts, validation, checkpoints and evaluations do not; resumes add up; rank 0's
clock decides). ``eval_at`` evaluates the model at those training minutes on the fixed
validation problems (rung 0 and region size of the learned planner) into ``curve.jsonl`` (rank
0; once per mark, surviving resumes; last.pt is written after each), and ``plateau_from`` ends
the run early on a plateau of rung 0 (:func:`cprpn.train.curve.protocol_stop`). A finished run
is evaluated once more at its end unless its last evaluation was at that step; resuming a run
the protocol has already stopped trains nothing.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from cprpn.data.store import CorridorDataset
from cprpn.errors import ConfigError, CprpnError, DatasetError
from cprpn.fsutil import atomic_write
from cprpn.losses import CompositeLoss, distill_loss
from cprpn.models.cprpn import build_model, resolve_config
from cprpn.train.config import BEST, CONFIG_FILE, CURVES_PNG, LAST, SUMMARY, TrainConfig
from cprpn.train.curve import BUDGET, RunCurve
from cprpn.train.distributed import (Dist, all_max, broadcast_buffers, gather_objects,
                                     setup_device, setup_dist, teardown_dist, wants_cuda)
from cprpn.train.metrics import LossWindow, better, evaluate, write_metrics
from cprpn.train.sampling import epoch_order, make_loader, rank_indices
from cprpn.train.schedule import make_scheduler, resolve_warmup
from cprpn.train.state import (Checkpointer, RunState, StopFlag, open_run, params_sha1,
                               seed_all)
from cprpn.viz import plot_curves

MAX_BAD_STEPS = 20  # non-finite updates in a row before the run gives up

_STOP_VERBS = {"done": "finished", "max_steps": "reached max_steps",
               "max_minutes": "reached max_minutes", "signal": "interrupted",
               "max_train_minutes": "reached max_train_minutes", "plateau": "stopped on a plateau"}
# stop reasons after which the run is over (max_minutes bounds one invocation only)
FINISHED = ("done", "max_steps", "max_train_minutes", "plateau")


def train(cfg: TrainConfig | dict[str, Any]) -> dict[str, Any]:
    """Train (or resume) a CP-RPN run; returns a summary dict (also written to summary.json).

    ``summary["stopped"]`` is "done" (all epochs), "max_steps", "max_minutes" or "signal".
    """
    if isinstance(cfg, dict):
        cfg = TrainConfig.from_dict(cfg)
    t_start = time.monotonic()
    if not cfg.data:
        raise ConfigError("train config: no training data folder given (data)")
    want_cuda = wants_cuda(cfg.device)
    d = setup_dist(want_cuda)
    device = setup_device(want_cuda, d)
    prev_threads = torch.get_num_threads()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    try:
        return Trainer(cfg, d, device, t_start).run()
    finally:
        torch.set_num_threads(prev_threads)
        teardown_dist(d)


class Trainer:
    """One invocation of a run, from its folder to its summary (use ``train``)."""

    def __init__(self, cfg: TrainConfig, d: Dist, device: torch.device, t_start: float) -> None:
        self.cfg, self.d, self.device, self.t_start = cfg, d, device, t_start
        self.run_dir = Path(cfg.out)
        self.last_path, self.best_path = self.run_dir / LAST, self.run_dir / BEST
        self.state = RunState()
        self.window = LossWindow()
        self.stopped = "done"  # why the run stopped: done, max_steps, max_minutes, signal
        self.speed = float("nan")  # steps/s of the last log window
        self.bad_in_row = 0  # consecutive skipped (non-finite) updates
        self.saved_step = -1  # step of the newest last.pt
        self.last_ckpt_time = -math.inf  # when last.pt was last written (set as training starts)
        self.last_plot = -math.inf  # when curves.png was last drawn
        self.curve: RunCurve | None = None  # the protocol's evaluations (rank 0 only)
        self.protocol = cfg.protocol()

    def say(self, msg: str) -> None:
        """Print a progress line (rank 0 only)."""
        if self.d.main:
            print(f"[train] {msg}", flush=True)

    def _elapsed(self, now: float) -> float:
        """Seconds of the whole run (earlier invocations included) at monotonic time ``now``."""
        return self.state.elapsed_before + (now - self.t_start)

    # --- set-up phases ---------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        """Set up, train until done or stopped, and return the summary."""
        ckpt = open_run(self.cfg, self.run_dir, self.say)
        resumed = ckpt is not None
        resolve_config(self.cfg.model)  # a bad model name fails before anything is written
        self._build_data()
        self._build_model(fresh=not resumed)
        if resumed:
            self.state = self.checkpointer.restore(ckpt, self.last_path, self.say)
            self.saved_step = self.state.step
            del ckpt
        self._wrap_and_announce()
        bar = tqdm(total=self.target_steps, initial=self.state.step,
                   disable=not (self.cfg.progress and self.d.main), dynamic_ncols=True,
                   mininterval=1.0 if sys.stderr.isatty() else 30.0, desc="train", unit="step")
        self.last_ckpt_time = time.monotonic()
        if resumed:  # drop the records the stopped run logged after its checkpoint
            self._flush_logs(plot=False)
        if self.protocol.active and self.d.main:
            from cprpn.planning.predictor import trained_resolution_m

            self.curve = RunCurve(self.run_dir, "cprpn", self.protocol,
                                  trained_resolution_m(self.cfg.net_scale), self.say)
        self.net.train()
        with StopFlag() as flag:
            if self._agree(self._protocol_stop()):  # a resumed run the protocol had stopped
                pass
            else:
                while self.state.epoch < self.cfg.epochs and self.state.step < self.target_steps:
                    if self._run_epoch(flag, bar):
                        break
        bar.close()
        return self._finish(flag.signum)

    def _agree(self, reason: str | None) -> bool:
        """Rank 0's protocol stop ``reason`` for every rank (sets ``self.stopped``)."""
        code = {None: 0.0, "max_train_minutes": 1.0, "plateau": 2.0}[reason if self.d.main else None]
        agreed = all_max([code], self.d, self.device)[0]
        if agreed:
            self.stopped = "max_train_minutes" if agreed == 1.0 else "plateau"
        return bool(agreed)

    def _protocol_stop(self) -> str | None:
        """Rank 0: the budget (``max_train_minutes``) or the plateau rule, now."""
        minutes = self.state.train_s / 60
        if self.curve is not None:
            why = self.curve.stop(minutes)
        elif self.cfg.max_train_minutes is not None and minutes >= self.cfg.max_train_minutes:
            why = BUDGET
        else:
            why = None
        return "max_train_minutes" if why == BUDGET else why

    def _position(self, now: float) -> dict[str, Any]:
        st = self.state
        return {"minutes": st.train_s / 60, "steps": st.step, "samples": st.samples,
                "cpu_s": round(st.cpu_s, 2), "wall_s": round(self._elapsed(now), 2)}

    def _evaluate(self, kind: str) -> None:
        """Rank 0 evaluates at the marks due (``kind`` "mark") or at the end; the others wait at
        the next collective."""
        if self.curve is None:
            return
        marks = self.curve.due(self.state.train_s / 60) if kind == "mark" else []
        if kind == "mark" and not marks:
            return
        self.curve.evaluate(self.model, kind, self._position(time.monotonic()), marks)

    def _build_data(self) -> None:
        """Datasets, config.json, and the run's length in steps."""
        cfg, d = self.cfg, self.d
        # Every rank reads every folder; the sample order is shared (epoch_order).
        view = {"net_scale": cfg.net_scale, "net_size": cfg.net_size,
                "channels": resolve_config(cfg.model).in_chans}
        self.train_ds = CorridorDataset(cfg.data, augment=cfg.augment, seed=cfg.seed,
                                        max_samples=cfg.max_train_samples,
                                        cache_shards=max(2, cfg.shard_group), **view)
        self.val_ds = (CorridorDataset(cfg.val_data, augment=False, seed=cfg.seed, cache_shards=2, **view)
                       if cfg.val_data else None)
        if d.main:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            atomic_write(self.run_dir / CONFIG_FILE, json.dumps(cfg.to_dict(), indent=2) + "\n")
        self.steps_per_epoch = len(self.train_ds) // (d.world * cfg.batch_size)
        if self.steps_per_epoch < 1:
            raise DatasetError(f"{len(self.train_ds)} training samples cannot fill one step of "
                               f"{d.world} x {cfg.batch_size} samples")
        self.total_steps = cfg.epochs * self.steps_per_epoch
        self.target_steps = min(self.total_steps, cfg.max_steps or self.total_steps)
        self.warmup = resolve_warmup(cfg, self.total_steps)

    def _build_model(self, fresh: bool) -> None:
        """Model, optimiser, schedule and loss (``init_weights`` only for a ``fresh`` run).

        Same seed on every rank: identical initial weights; then a per-rank stream for
        drop-path etc.
        """
        cfg = self.cfg
        seed_all(cfg.seed)
        self.model = build_model(cfg.model).to(self.device)
        if cfg.init_weights and fresh:
            self._load_init_weights()
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, betas=cfg.betas,
                                     eps=cfg.eps, weight_decay=cfg.weight_decay)
        self.sched = make_scheduler(self.opt, cfg, self.warmup, self.total_steps)
        self.loss_fn = CompositeLoss(cfg.lambda_conn, cfg.lambda_topo, cfg.topo_every,
                                     cfg.use_conn, cfg.use_topo, cfg.class_weight, cfg.conn_tau,
                                     cfg.topo_downsample, topo_metric=cfg.topo_metric)
        self.teacher = self._load_teacher() if cfg.teacher else None
        seed_all(cfg.seed + 1000 * self.d.rank)
        self.checkpointer = Checkpointer(cfg, self.d, self.model, self.opt, self.sched,
                                         self.steps_per_epoch, self.total_steps)

    def _load_init_weights(self) -> None:
        """Fine-tune: weights only, fresh optimiser and schedule."""
        from cprpn.models.checkpoint import differs_beyond_depth, load_model, shrink_depth, widen_input

        init = load_model(self.cfg.init_weights)
        if init.config == self.model.config:
            self.model.load_state_dict(init.state_dict())
        elif init.config.replace(in_chans=self.model.config.in_chans) == self.model.config:
            widen_input(self.model, init)  # e.g. the shipped 2-channel weights -> a hint model
        elif not differs_beyond_depth(init.config, self.model.config):
            shrink_depth(self.model, init)  # e.g. the shipped weights -> the fast "cpu-lite" model
        else:
            raise ConfigError(f"--init-weights {self.cfg.init_weights} holds a different model "
                              f"config than --model {self.cfg.model!r}; pass the matching --model")
        self.say(f"initialised from {self.cfg.init_weights}")

    def _load_teacher(self) -> torch.nn.Module:
        """The frozen teacher network (distillation); it must read the student's input."""
        from cprpn.models.checkpoint import load_model

        teacher = load_model(self.cfg.teacher).to(self.device).eval()
        if teacher.config.in_chans != self.model.config.in_chans:
            raise ConfigError(f"teacher {self.cfg.teacher} reads {teacher.config.in_chans} input "
                              f"channels, the student {self.model.config.in_chans}")
        for p in teacher.parameters():
            p.requires_grad_(False)
        self.say(f"distilling from {self.cfg.teacher} (lambda {self.cfg.lambda_distill}, "
                 f"T {self.cfg.distill_temperature})")
        return teacher

    def _wrap_and_announce(self) -> None:
        """DDP wrapper (when distributed) and the run's opening lines."""
        cfg, d = self.cfg, self.d
        n_params = sum(p.numel() for p in self.model.parameters())
        self.net: torch.nn.Module = self.model
        if d.active:
            self.net = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[d.local_rank] if self.device.type == "cuda" else None)
        val_ds = self.val_ds
        n_val = 0 if val_ds is None else min(len(val_ds), cfg.max_val_samples or len(val_ds))
        self.say(f"device {self.device} x {d.world} process(es), {n_params / 1e6:.2f} M "
                 f"parameters; {len(self.train_ds)} training samples, {self.steps_per_epoch} "
                 f"steps/epoch, {self.total_steps} steps in {cfg.epochs} epochs (warm-up "
                 f"{self.warmup}); {n_val} validation samples")
        if val_ds is None:
            self.say("no validation data: best.pt will not be written")
        self.say(f"checkpoints in {self.run_dir}; resume with: cprpn train --out {self.run_dir} "
                 "--resume")

    # --- training phases -------------------------------------------------------------------------

    def _run_epoch(self, flag: StopFlag, bar: Any) -> bool:
        """Train the rest of the current epoch; True when the run must stop now."""
        cfg, st = self.cfg, self.state
        self.train_ds.set_epoch(st.epoch)
        order = epoch_order(self.train_ds, cfg.seed, st.epoch, cfg.shard_group)
        n_batches = min(self.steps_per_epoch, st.batch_in_epoch + (self.target_steps - st.step))
        idx = rank_indices(order, st.batch_in_epoch, n_batches, cfg.batch_size, self.d.rank,
                           self.d.world)
        loader = make_loader(self.train_ds, idx, cfg.batch_size, cfg.num_workers,
                             cfg.seed * 100_003 + st.epoch, self.device.type == "cuda")
        stop_now = False
        t_step, c_step = time.monotonic(), time.process_time()
        for batch in loader:
            parts, grad_norm = self._step(batch)
            now = time.monotonic()
            st.train_s += now - t_step
            st.cpu_s += time.process_time() - c_step
            st.samples += cfg.batch_size * self.d.world
            self.window.add(parts, grad_norm, now - t_step)
            bar.update(1)
            if st.step % cfg.log_every_steps == 0 or st.step == self.target_steps:
                self._log_window(now, bar)
            stop_now, ckpt_due, mark_due = self._poll(flag, now)
            if mark_due:  # evaluate, then write last.pt with the weights just evaluated
                self._evaluate("mark")
                ckpt_due = True
                if not stop_now and self._agree(self._protocol_stop()):
                    stop_now = True
            epoch_done = st.batch_in_epoch >= self.steps_per_epoch
            if cfg.val_every_steps and st.step % cfg.val_every_steps == 0 and not epoch_done:
                self._validate()
            due = ckpt_due or st.step % cfg.checkpoint_every_steps == 0
            if not epoch_done and (stop_now or due):
                self._save_last()
            if stop_now or epoch_done:
                break
            t_step, c_step = time.monotonic(), time.process_time()
        if st.batch_in_epoch >= self.steps_per_epoch:
            st.epoch += 1
            st.batch_in_epoch = 0
            self._validate()
            self._save_last()
        return stop_now

    def _step(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, float], float | None]:
        """One update; returns the loss parts and the gradient norm (None when skipped).

        A non-finite loss or gradient on any rank skips the update on every rank.
        """
        cfg, device = self.cfg, self.device
        x = batch["input"].to(device, non_blocking=True)
        y = batch["target"].to(device, non_blocking=True)
        free = batch["free"].to(device, non_blocking=True)
        use_amp = cfg.amp and device.type == "cuda"
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_amp):
            logits = self.net(x)  # (B, 2, H, W)
        total, parts = self.loss_fn(logits, y, step=self.state.step, free=free)
        if self.teacher is not None:
            with torch.no_grad():
                soft = self.teacher(x)
            dist = distill_loss(logits, soft, cfg.distill_temperature)
            total = total + cfg.lambda_distill * dist
            parts["distill"] = float(dist.detach())
            parts["total"] = float(total.detach())
        bad = 0.0 if math.isfinite(parts["total"]) else 1.0
        finite = all_max([bad], self.d, device)[0] == 0  # all ranks skip together
        self.opt.zero_grad(set_to_none=True)
        grad_norm = None
        if finite:
            total.backward()
            # DDP has averaged the gradients, so every rank sees the same norm.
            grad_norm = float(torch.nn.utils.clip_grad_norm_(
                self.model.parameters(), cfg.grad_clip if cfg.grad_clip > 0 else math.inf))
            finite = math.isfinite(grad_norm)
        if finite:
            self.opt.step()
            self.bad_in_row = 0
        else:
            self._skip_update(parts, grad_norm)
            grad_norm = None
        self.sched.step()
        self.state.step += 1
        self.state.batch_in_epoch += 1
        return parts, grad_norm

    def _skip_update(self, parts: dict[str, float], grad_norm: float | None) -> None:
        """Count a skipped update; too many in a row end the run (last.pt stays the good one)."""
        self.bad_in_row += 1
        step = self.state.step
        self.say(f"non-finite loss or gradient at step {step} (loss parts {parts}, "
                 f"grad norm {grad_norm}); update skipped")
        if self.bad_in_row >= MAX_BAD_STEPS:
            raise CprpnError(f"{MAX_BAD_STEPS} non-finite updates in a row at step {step}; "
                             f"stopping (last good state: {self.last_path})")

    def _log_window(self, now: float, bar: Any) -> None:
        """Close the log window: one train record, the progress bar, the metrics files."""
        st = self.state
        rec = self.window.record(st.step, st.epoch, round(self._elapsed(now), 2),
                                 self.sched.get_last_lr()[0])
        self.speed = rec["steps_per_s"]
        st.history.append(rec)
        bar.set_postfix(loss=f"{rec['loss']:.4f}", sps=f"{self.speed:.2f}")
        self._flush_logs(plot=False)
        self.window.reset()

    def _poll(self, flag: StopFlag, now: float) -> tuple[bool, bool, bool]:
        """(stop now, checkpoint due by time, an eval mark due), agreed by all ranks in one
        collective (the training-minute budget and the marks by rank 0's clock)."""
        cfg, st = self.cfg, self.state
        minutes = (now - self.t_start) / 60
        train_min = st.train_s / 60
        main = self.d.main
        sig, over_time, over_budget, ckpt_due, mark_due = all_max(
            [1.0 if flag.signum is not None else 0.0,
             1.0 if cfg.max_minutes is not None and minutes >= cfg.max_minutes else 0.0,
             1.0 if main and cfg.max_train_minutes is not None and train_min >= cfg.max_train_minutes else 0.0,
             1.0 if cfg.checkpoint_every_minutes and
             now - self.last_ckpt_time >= 60 * cfg.checkpoint_every_minutes else 0.0,
             1.0 if main and self.curve is not None and self.curve.due(train_min) else 0.0],
            self.d, self.device)
        stop = True
        if sig:
            self.stopped = "signal"
        elif over_time:
            self.stopped = "max_minutes"
        elif over_budget:
            self.stopped = "max_train_minutes"
        elif self.target_steps <= st.step < self.total_steps:
            self.stopped = "max_steps"
        else:
            stop = False
        return stop, bool(ckpt_due), bool(mark_due)

    # --- validation, checkpoints, files ----------------------------------------------------------

    def _validate(self) -> None:
        """Validate (collective), record it, and write best.pt when it improves."""
        if self.val_ds is None:
            return
        st = self.state
        t0 = time.monotonic()
        broadcast_buffers(self.model, self.d)
        val = evaluate(self.model, self.val_ds, self.cfg, self.device, self.d)
        improved = better(val, st.best)
        rec = {"kind": "val", "step": st.step, "epoch": st.epoch,
               "elapsed_s": round(self._elapsed(time.monotonic()), 2), **val, "best": improved}
        st.history.append(rec)
        if improved:
            st.best = {"step": st.step, **val}
            self._save(self.best_path, "best")
        self.say(f"val @ step {st.step}: conn {val['val_conn']:.4f}  IoU {val['val_iou']:.4f}  "
                 f"region {val['val_region_px']:.0f} px  loss {val['val_loss']:.4f}  "
                 f"({val['val_n']} samples, {time.monotonic() - t0:.1f} s)"
                 + ("  [best]" if improved else ""))
        self._flush_logs(plot=True)

    def _save(self, path: Path, kind: str) -> None:
        """Collective checkpoint write (see ``Checkpointer.save``)."""
        self.checkpointer.save(path, kind, self.state, self._elapsed(time.monotonic()))

    def _save_last(self) -> None:
        """Write last.pt and remember when and at which step."""
        self.saved_step = self.state.step
        self._save(self.last_path, "last")
        self.last_ckpt_time = time.monotonic()

    def _flush_logs(self, plot: bool, force: bool = False) -> None:
        """Rewrite the metrics files; redraw curves.png at most every ``plot_every_minutes``."""
        if not self.d.main:
            return
        write_metrics(self.run_dir, self.state.history)
        every = self.cfg.plot_every_minutes
        if not plot or every is None:
            return
        if force or time.monotonic() - self.last_plot >= 60 * every:
            plot_curves(self.state.history, self.run_dir / CURVES_PNG)
            self.last_plot = time.monotonic()

    def _finish(self, signum: int | None) -> dict[str, Any]:
        """Last checkpoint, final files and curves; the summary (summary.json on rank 0)."""
        st = self.state
        if self.stopped == "done" and st.step < self.total_steps:
            self.stopped = "max_steps"  # the loop ended on max_steps at an epoch end
        if self.curve is not None and self.stopped in FINISHED and self.curve.last_step() != st.step:
            self._evaluate("end")
        if self.saved_step != st.step:
            self._save_last()
        self._flush_logs(plot=True, force=True)
        broadcast_buffers(self.model, self.d)
        shas = gather_objects(params_sha1(self.model), self.d)
        summary = {
            "run_dir": str(self.run_dir), "stopped": self.stopped, "step": st.step,
            "epoch": st.epoch, "batch_in_epoch": st.batch_in_epoch,
            "total_steps": self.total_steps, "steps_per_epoch": self.steps_per_epoch,
            "world_size": self.d.world, "device": str(self.device), "steps_per_s": self.speed,
            "best": st.best,
            "last_val": next((r for r in reversed(st.history) if r["kind"] == "val"), None),
            "elapsed_s": round(time.monotonic() - self.t_start, 2),
            "last_checkpoint": str(self.last_path),
            "best_checkpoint": str(self.best_path) if self.best_path.exists() else None,
            "rank_params_sha1": shas,
            "signal": signum,
            "finished": self.stopped in FINISHED,
            "stop_note": (self.curve.note(self.stopped, st.train_s / 60) if self.curve is not None
                          else self.stopped),
            "train_minutes": st.train_s / 60, "cpu_minutes": st.cpu_s / 60,
            "samples_seen": st.samples, "wall_minutes": self._elapsed(time.monotonic()) / 60,
            **(self.curve.summary() if self.curve is not None else {}),
        }
        if self.d.main:
            atomic_write(self.run_dir / SUMMARY, json.dumps(summary, indent=2) + "\n")
            best = st.best
            self.say(f"{_STOP_VERBS[self.stopped]} at step {st.step}/{self.total_steps}; last "
                     f"checkpoint {self.last_path}"
                     + (f", best {self.best_path} (conn {best['val_conn']:.4f} at step "
                        f"{best['step']})" if best else ""))
            if st.step < self.total_steps:
                self.say(f"resume with: cprpn train --out {self.run_dir} --resume")
        return summary
