"""The learning-rate schedule: linear warm-up, then cosine decay, Noam's inverse square root or a
constant rate.

The schedule is a pure function of the step, so a resumed run continues on the same curve; the
step count of the whole run (all epochs) fixes its length, and ``max_steps`` only cuts it short.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from cprpn.train.config import TrainConfig

WARMUP_MAX_STEPS = 3200  # the paper's warm-up, reached by runs of 64,000 steps or more
WARMUP_FRACTION = 0.05  # shorter runs warm up over this fraction of their steps


def resolve_warmup(cfg: TrainConfig, total_steps: int) -> int:
    """Warm-up steps: the configured value, or min(3200, 5 % of the run) (3,200 at paper scale)."""
    if cfg.warmup_steps is not None:
        return int(cfg.warmup_steps)
    return max(1, min(WARMUP_MAX_STEPS, round(WARMUP_FRACTION * total_steps)))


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


def make_scheduler(opt: torch.optim.Optimizer, cfg: TrainConfig, warmup: int,
                   total_steps: int) -> torch.optim.lr_scheduler.LambdaLR:
    """The run's LR scheduler over ``opt`` (stepped once per update, skipped updates included).

    A plain lambda on purpose: LambdaLR stores no state for functions, so the checkpoint holds
    only the step count and the curve comes from the config.
    """
    return torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, warmup, total_steps, cfg.schedule, cfg.min_lr_ratio))
