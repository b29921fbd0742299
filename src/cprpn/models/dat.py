"""The DAT++-style hierarchical encoder: conv stem, then four stages at strides 4/8/16/32.

Stem: 3x3 stride-2 conv, LayerNorm, GELU, 3x3 stride-2 conv, LayerNorm (overlapping patches,
stride 4). Between stages: 3x3 stride-2 conv + LayerNorm. Each stage is a list of
``TransformerBlock`` whose attention kind comes from ``ModelConfig.block_kinds()``:
"N" neighbourhood, "D" deformable, "W" windowed MHSA, "G" global MHSA. Every stage output gets
a LayerNorm before it is handed to the decoder (as DAT++ does for dense prediction).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from .layers import (
    DeformableAttention2d,
    GlobalAttention2d,
    LayerNorm2d,
    NeighborhoodAttention2d,
    TransformerBlock,
    WindowAttention2d,
)

if TYPE_CHECKING:
    from .cprpn import ModelConfig

__all__ = ["DATEncoder", "make_attention"]


def make_attention(kind: str, cfg: ModelConfig, stage: int) -> nn.Module:
    """The attention module of one block of ``stage`` (0-based) for block kind ``kind``."""
    dim, heads = cfg.dims[stage], cfg.heads[stage]
    if kind == "N":
        return NeighborhoodAttention2d(dim, heads, cfg.window, cfg.na_block, cfg.na_rpb)
    if kind == "D":
        return DeformableAttention2d(
            dim, heads, cfg.groups[stage], cfg.offset_kernels[stage], cfg.offset_strides[stage],
            cfg.offset_range, cfg.rpb_extents[stage] if cfg.deform_rpb else None,
            cfg.deform_max_side)
    if kind == "W":
        return WindowAttention2d(dim, heads, cfg.window)
    if kind == "G":
        return GlobalAttention2d(dim, heads)
    raise ValueError(f"unknown block kind {kind!r}")


class DATEncoder(nn.Module):
    """Image (B, in_chans, H, W) with H, W multiples of 32 -> four feature maps at strides 4..32."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d0 = cfg.dims[0]
        self.stem = nn.Sequential(
            nn.Conv2d(cfg.in_chans, d0 // 2, 3, 2, 1), LayerNorm2d(d0 // 2), nn.GELU(),
            nn.Conv2d(d0 // 2, d0, 3, 2, 1), LayerNorm2d(d0),
        )
        kinds = cfg.block_kinds()
        total = sum(cfg.depths)
        rates = [cfg.drop_path * i / max(total - 1, 1) for i in range(total)]  # linear decay rule
        self.downsamples = nn.ModuleList()
        self.stages = nn.ModuleList()
        self.out_norms = nn.ModuleList()
        n = 0
        for s, dim in enumerate(cfg.dims):
            if s == 0:
                self.downsamples.append(nn.Identity())
            else:
                self.downsamples.append(nn.Sequential(
                    nn.Conv2d(cfg.dims[s - 1], dim, 3, 2, 1), LayerNorm2d(dim)))
            blocks = []
            for kind in kinds[s]:
                attn = make_attention(kind, cfg, s)
                blocks.append(TransformerBlock(dim, attn, cfg.mlp_ratio, rates[n]))
                n += 1
            self.stages.append(nn.Sequential(*blocks))
            self.out_norms.append(LayerNorm2d(dim))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)  # (B, d0, H/4, W/4)
        feats = []
        for down, stage, norm in zip(self.downsamples, self.stages, self.out_norms):
            x = stage(down(x))  # (B, d_s, H/2^(s+2), W/2^(s+2))
            feats.append(norm(x))
        return feats
