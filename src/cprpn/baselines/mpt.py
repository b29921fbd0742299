"""Motion Planning Transformer (Johnson et al.), at CPU size (BASELINES.md §1).

As in MPT's ``transformer/Models.py``: a conv patch stem turns the 2-channel input into a grid of
tokens, a fixed sinusoidal table of 40 × 40 positions is added (a random window of it in
training, the top-left window at evaluation, so maps up to 40 tokens a side work), then dropout,
LayerNorm and a post-LN encoder (residual, then LayerNorm eps 1e-6; attention projections
without bias; ReLU FFN; dropout 0.1), and a per-token linear head with 2 logits.

Deviations for CPU (stated in the README's Table I notes):

- the 240² / 0.1 m view instead of 480² / 0.05 m, with the stem's strides halved: conv 3×3
  (2→6), max-pool 2, ReLU, conv 3×3 (6→16), ReLU, conv 5×5 stride 5 (16→d): token stride 10 px
  and receptive field 16 px at 240², the same 24 × 24 tokens and ground footprint as MPT's
  20 px / 32 px at 480² (:mod:`cprpn.baselines.anchors`);
- d_model 256, 4 layers, 4 heads of ordinary width d_model/heads, FFN 512 (MPT: 512, 6 layers,
  3 heads of d_k 512 / d_v 256, FFN 1024); no gradient checkpointing (it only slows a CPU).

Labels (MPT's ``PathDataLoader``): positive anchors are tokens whose centre is within 1.12 m
(11.2 view px) of the ground-truth path resampled every 0.4 m (4 px) — our any-angle optimum, not
MPT's RRT* path; negatives are drawn uniformly without replacement from the other tokens, twice as
many as positives. Loss: cross-entropy over each sample's anchors, averaged per sample and summed
over the batch. Mask at inference: the union of the 16 px patch squares of tokens whose argmax is
"path" (MPT's ``get_patch``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from cprpn.baselines.anchors import patch_mask, positive_tokens, sample_negatives
from cprpn.baselines.checkpoint import resolve_config

NAME = "mpt"
NEEDS_PATH = True  # anchors come from the path
# MPT: Adam betas (0.9, 0.98), eps 1e-9, Noam schedule peaking at ~5.5e-4 after 3200 steps.
# Here: the same peak and the same inverse-square-root decay, warm-up shrunk 8x to 400 steps
# for a CPU budget of a few thousand steps (cprpn.train.schedule's "invsqrt").
TRAIN_RECIPE = {"optimizer": "adam", "lr": 5.5e-4, "betas": (0.9, 0.98), "eps": 1e-9,
                "schedule": "invsqrt", "warmup_steps": 400, "batch_size": 8}


@dataclass(frozen=True)
class MPTConfig:
    in_chans: int = 2      # the 2-channel encoding of cprpn.data.encoding
    d_model: int = 256     # token width (MPT: 512)
    n_layers: int = 4      # encoder layers (MPT: 6)
    n_heads: int = 4       # heads of width d_model / n_heads (MPT: 3 heads of d_k 512)
    d_inner: int = 512     # FFN hidden width (MPT: 1024)
    dropout: float = 0.1   # as MPT
    pe_side: int = 40      # positional table of pe_side² entries (MPT: 40 x 40)


DEFAULT_CONFIG: dict = asdict(MPTConfig())
TINY_CONFIG: dict = asdict(MPTConfig(d_model=16, n_layers=1, n_heads=2, d_inner=32))


def sinusoid_table(n: int, d: int) -> torch.Tensor:
    """(n, d) Vaswani table: sin on even columns, cos on odd ones."""
    pos = torch.arange(n, dtype=torch.float64)[:, None]
    rate = torch.pow(10000.0, -2.0 * (torch.arange(d) // 2).double() / d)[None, :]
    ang = pos * rate
    table = torch.where(torch.arange(d)[None, :] % 2 == 0, torch.sin(ang), torch.cos(ang))
    return table.float()


class EncoderLayer(nn.Module):
    """Post-LN: x = LN(x + drop(MHA(x))); x = LN(x + drop(FFN(x)))."""

    def __init__(self, c: MPTConfig) -> None:
        super().__init__()
        self.attn = nn.MultiheadAttention(c.d_model, c.n_heads, dropout=c.dropout, bias=False,
                                          batch_first=True)
        self.drop1 = nn.Dropout(c.dropout)
        self.norm1 = nn.LayerNorm(c.d_model, eps=1e-6)
        self.ffn = nn.Sequential(nn.Linear(c.d_model, c.d_inner), nn.ReLU(inplace=True),
                                 nn.Linear(c.d_inner, c.d_model))
        self.drop2 = nn.Dropout(c.dropout)
        self.norm2 = nn.LayerNorm(c.d_model, eps=1e-6)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, _ = self.attn(x, x, x, need_weights=False)
        x = self.norm1(x + self.drop1(a))
        return self.norm2(x + self.drop2(self.ffn(x)))


class MPT(nn.Module):
    """(B, 2, H, W) input -> (B, rows, cols, 2) per-token logits (background, path)."""

    def __init__(self, config: MPTConfig) -> None:
        super().__init__()
        if config.d_model % config.n_heads:
            raise ValueError(f"d_model {config.d_model} is not a multiple of n_heads {config.n_heads}")
        self.config = config
        c = config
        self.stem = nn.Sequential(  # geometry: anchors.STEM_LAYERS
            nn.Conv2d(c.in_chans, 6, 3), nn.MaxPool2d(2), nn.ReLU(inplace=True),
            nn.Conv2d(6, 16, 3), nn.ReLU(inplace=True),
            nn.Conv2d(16, c.d_model, 5, stride=5, padding=3))
        self.register_buffer("pe", sinusoid_table(c.pe_side ** 2, c.d_model), persistent=False)
        self.drop = nn.Dropout(c.dropout)
        self.norm = nn.LayerNorm(c.d_model, eps=1e-6)
        self.layers = nn.ModuleList(EncoderLayer(c) for _ in range(c.n_layers))
        self.head = nn.Linear(c.d_model, 2)
        for name, p in self.named_parameters():  # MPT's Transformer init
            if p.dim() > 1 and not name.startswith("stem"):
                nn.init.xavier_uniform_(p)

    def positions(self, rows: int, cols: int) -> torch.Tensor:
        """(rows·cols, d) table entries: a random window in training, the top-left one in eval."""
        side = self.config.pe_side
        if rows > side or cols > side:
            raise ValueError(f"{rows}x{cols} tokens exceed the {side}x{side} positional table")
        oy = ox = 0
        if self.training:  # torch's RNG: seeded and restored by the trainer
            oy = int(torch.randint(0, side - rows + 1, ()))
            ox = int(torch.randint(0, side - cols + 1, ()))
        r = torch.arange(rows, device=self.pe.device)[:, None] + oy
        cc = torch.arange(cols, device=self.pe.device)[None, :] + ox
        return self.pe[(r * side + cc).reshape(-1)]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        t = self.stem(x)                                  # (B, d, rows, cols)
        b, _, rows, cols = t.shape
        t = t.flatten(2).transpose(1, 2)                  # (B, rows·cols, d)
        t = self.norm(self.drop(t + self.positions(rows, cols)))
        for layer in self.layers:
            t = layer(t)
        return self.head(t).reshape(b, rows, cols, 2)


def build_model(config: dict) -> MPT:
    """The MPT of ``config`` (DEFAULT_CONFIG updated; unknown keys are an error)."""
    return MPT(MPTConfig(**resolve_config(DEFAULT_CONFIG, config, NAME)))


def anchor_labels(path: np.ndarray, grid: tuple[int, int], rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(anchors, labels), both (rows, cols): anchors = positives + 2x sampled negatives,
    labels 1 on positives."""
    pos = positive_tokens(path, grid)
    neg = sample_negatives(pos, rng)
    return pos | neg, pos


def training_loss(model: MPT, items: list[dict], rng: np.random.Generator
                  ) -> tuple[torch.Tensor, dict[str, float]]:
    """Anchor cross-entropy, mean per sample, summed over the batch (MPT's train.py)."""
    x = torch.stack([it["input"] for it in items])
    logits = model(x)                                      # (B, rows, cols, 2)
    grid = tuple(logits.shape[1:3])
    total = logits.new_zeros(())
    n_pos = n_anchor = correct = 0
    for i, it in enumerate(items):
        anchors, pos = anchor_labels(it["path"].numpy(), grid, rng)
        a = torch.from_numpy(anchors)
        y = torch.from_numpy(pos[anchors].astype(np.int64))
        li = logits[i][a]                                  # (n_anchors, 2)
        total = total + F.cross_entropy(li, y)
        n_pos += int(pos.sum())
        n_anchor += int(anchors.sum())
        correct += int((li.argmax(1) == y).sum())
    n = max(len(items), 1)
    return total, {"ce": float(total.detach()) / n, "positives": n_pos / n,
                   "anchor_acc": correct / max(n_anchor, 1)}


def predict_mask(model: MPT, x: torch.Tensor) -> np.ndarray:
    """(B, 2, h, w) input -> (B, h, w) bool: patch squares of tokens classified "path"."""
    logits = model(x)
    tokens = (logits[..., 1] > logits[..., 0]).cpu().numpy()
    h, w = x.shape[-2:]
    return np.stack([patch_mask(t, (h, w)) for t in tokens])

