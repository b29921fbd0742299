"""UNet-RRT*'s network: the U-Net of the MPT code base, at CPU size (BASELINES.md §2).

Architecture as in MPT's ``unet/Models.py``: ``levels`` rounds of max-pool 2 + double conv on the
way down (widths b, 2b, 4b, 8b and a bottleneck of 8b, i.e. 16b/2 with bilinear upsampling), and
back up with bilinear ×2 upsampling (align_corners), size padding and concatenation
[skip, upsampled], each block two rounds of (3×3 conv, BatchNorm, ReLU), a final 1×1 conv to 2
logits per pixel. Input: the 2-channel encoding (free map, start −1 / goal +1 squares).

Deviation for CPU (stated in the README's Table I notes): base width ``b`` = 16 instead of 32
(a quarter of the MACs), and the 240² / 0.1 m view instead of 480² / 0.05 m (another quarter).

Target: MPT's blocky patch mask — the union of the 16 px patch squares (32 px at 480²) of the
tokens within 1.12 m of the ground-truth path (:mod:`cprpn.baselines.anchors`), not cprpn's
corridor; the path is our any-angle optimum, not MPT's RRT* path. Loss: pixel cross-entropy plus
(1 − Dice), Dice on the softmax of both channels against the one-hot target, pooled over the
batch (eps 1e-6), as MPT's ``train_unet.py``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from cprpn.baselines.anchors import patch_target
from cprpn.baselines.checkpoint import resolve_config

NAME = "unet"
NEEDS_PATH = True  # the target is built from the path's anchors
# Adam lr 1e-4 as MPT's train_unet.py; its StepLR (x0.1 every 30 of 70 epochs) is not reached by
# a CPU budget, so the rate stays constant
TRAIN_RECIPE = {"optimizer": "adam", "lr": 1e-4, "betas": (0.9, 0.999), "eps": 1e-8,
                "schedule": "constant", "warmup_steps": 0, "batch_size": 8}
DICE_EPS = 1e-6


@dataclass(frozen=True)
class UNetConfig:
    in_chans: int = 2     # the 2-channel encoding of cprpn.data.encoding
    base_width: int = 16  # width of the first level (MPT: 32; halved for CPU)
    levels: int = 4       # max-pool steps down (MPT: 4)


DEFAULT_CONFIG: dict = asdict(UNetConfig())
TINY_CONFIG: dict = asdict(UNetConfig(base_width=4, levels=2))


class DoubleConv(nn.Sequential):
    """(3×3 conv, BatchNorm, ReLU) twice."""

    def __init__(self, cin: int, cout: int, mid: int | None = None) -> None:
        mid = mid or cout
        super().__init__(nn.Conv2d(cin, mid, 3, padding=1, bias=False), nn.BatchNorm2d(mid),
                         nn.ReLU(inplace=True), nn.Conv2d(mid, cout, 3, padding=1, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class Up(nn.Module):
    """Bilinear ×2, pad to the skip's size, concatenate [skip, up], double conv (mid = in/2)."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv = DoubleConv(cin, cout, cin // 2)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)
        dy, dx = skip.shape[-2] - x.shape[-2], skip.shape[-1] - x.shape[-1]
        x = F.pad(x, [dx // 2, dx - dx // 2, dy // 2, dy - dy // 2])
        return self.conv(torch.cat([skip, x], dim=1))


class UNet(nn.Module):
    """(B, 2, H, W) input -> (B, 2, H, W) logits (background, mask)."""

    def __init__(self, config: UNetConfig) -> None:
        super().__init__()
        self.config = config
        b, n = config.base_width, config.levels
        enc = [b * 2 ** i for i in range(n)] + [b * 2 ** (n - 1)]  # last: bottleneck (16b/2)
        self.inc = DoubleConv(config.in_chans, enc[0])
        self.down = nn.ModuleList(DoubleConv(enc[i], enc[i + 1]) for i in range(n))
        outs = [enc[n - 2 - j] if j < n - 1 else b for j in range(n)]
        ins = [enc[n - 1 - j] + (enc[n] if j == 0 else outs[j - 1]) for j in range(n)]
        self.up = nn.ModuleList(Up(i, o) for i, o in zip(ins, outs))
        self.head = nn.Conv2d(b, 2, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Pad (zeros: occupied, no start/goal context) to a multiple of 2**levels so that every
        # max-pool halves a non-empty map, whatever the view's size; crop the logits back.
        h, w = x.shape[-2:]
        m = 2 ** self.config.levels
        x = F.pad(x, [0, -w % m, 0, -h % m])
        skips = [self.inc(x)]
        for block in self.down:
            skips.append(block(F.max_pool2d(skips[-1], 2)))
        y = skips.pop()
        for block in self.up:
            y = block(y, skips.pop())
        return self.head(y)[..., :h, :w]


def build_model(config: dict) -> UNet:
    """The U-Net of ``config`` (DEFAULT_CONFIG updated; unknown keys are an error)."""
    return UNet(UNetConfig(**resolve_config(DEFAULT_CONFIG, config, NAME)))


def training_loss(model: UNet, items: list[dict], rng: np.random.Generator
                  ) -> tuple[torch.Tensor, dict[str, float]]:
    """CE + (1 − Dice) against MPT's patch mask of each item's path (``rng`` is not needed)."""
    x = torch.stack([it["input"] for it in items])
    shape = tuple(x.shape[-2:])
    y = torch.from_numpy(np.stack([patch_target(it["path"].numpy(), shape) for it in items])).long()
    logits = model(x)                                              # (B, 2, H, W)
    ce = F.cross_entropy(logits, y)
    prob = torch.softmax(logits, dim=1)
    onehot = F.one_hot(y, 2).permute(0, 3, 1, 2).to(prob.dtype)
    dice = (2 * (prob * onehot).sum() + DICE_EPS) / (prob.sum() + onehot.sum() + DICE_EPS)
    loss = ce + (1 - dice)
    return loss, {"ce": float(ce.detach()), "dice": float(dice.detach()),
                  "mask_frac": float(y.float().mean())}


def predict_mask(model: UNet, x: torch.Tensor) -> np.ndarray:
    """(B, 2, h, w) input -> (B, h, w) bool mask: per-pixel argmax (MPT's ``get_patch_unet``)."""
    logits = model(x)
    return (logits[:, 1] > logits[:, 0]).cpu().numpy()
