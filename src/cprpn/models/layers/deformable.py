"""Deformable multi-head attention (DAT, Xia et al.) on (B, C, H, W) maps.

Keys and values come from a small set of sampling points instead of every pixel:

1. Reference points sit at the cell centres of a coarse Hk x Wk grid spread over the whole map.
   The natural grid is the output size of the offset network's strided depthwise conv (kernel k,
   stride s, padding k // 2: ceil(H / s) x ceil(W / s)); ``max_side`` caps each side, so
   Hk = min(ceil(H / s), max_side). Without the cap the key count grows with the map area and,
   since every query attends to every key, attention would cost area^2 (an 89 GB bias tensor for
   a 5000 x 5000 map); with it attention costs H * W * Hk * Wk, linear in area. A cap at or above
   the natural size changes nothing, which is how the "cpu" config's cap of 8 keeps its 480 x 480
   numbers (8 x 8 keys in every stage there).
2. The offset network (depthwise conv k x k stride s, LayerNorm, GELU, 1x1 conv to 2 channels)
   reads the queries of each channel group and predicts a (dx, dy) field on the natural grid.
   Offsets are bounded with tanh and scaled by ``offset_range`` cells of the natural grid (DAT's
   offset_range_factor; offset_range * s px of this stage), and the moved points are clamped to
   the map. Where the cap is active the field is read with bilinear interpolation at the capped
   reference points, and offsets keep their natural-grid scale: the offset of a reference point
   is then what the network predicts at that place, in the pixel units it was trained with.
   (Measured on the shipped weights at 960 x 960, against the uncapped 16 x 16 keys: corridor
   IoU at p >= 0.5 of 0.77-0.85 this way; average-pooling the field, or scaling offsets by the
   coarser capped cells, gave 0.2-0.58 and regions 2-4x larger.)
3. Each group's channels of the input are sampled at its points with bilinear ``grid_sample``;
   keys and values are 1x1 projections of the sampled features.
4. Every query attends to all Hk * Wk sampled keys. The relative position bias is a learned table
   over query-to-key displacements in pixels of this stage (covering +-(extent - 1) px), read with
   bilinear ``grid_sample`` at each continuous displacement (DAT's approach; displacements beyond
   the table use its border value), so the bias is defined for any input size; its cost is
   H * W * Hk * Wk like the attention's.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import LayerNorm2d, constant_mode, last_dim_contiguous, tokens_to_map

__all__ = ["DeformableAttention2d", "key_grid_side"]


def _capped(natural: int, max_side: int | None) -> int:
    return natural if max_side is None else min(natural, max_side)


def key_grid_side(n: int, kernel: int, stride: int, max_side: int | None) -> int:
    """Key-grid side for a feature side ``n``: the offset conv's output size, capped (item 1 of
    the module docstring); lets a cost estimate know the key count without running the net."""
    return _capped((n + 2 * (kernel // 2) - kernel) // stride + 1, max_side)


class DeformableAttention2d(nn.Module):
    """DAT deformable attention. ``sample_points`` returns the sampled positions for inspection.

    ``max_side``: cap on each side of the key grid (None: the offset network's natural grid,
    whose size grows with the map)."""

    def __init__(self, dim: int, heads: int, groups: int = 1, offset_kernel: int = 5,
                 offset_stride: int = 4, offset_range: float = 2.0,
                 rpb_extent: int | None = 16, max_side: int | None = None) -> None:
        super().__init__()
        if dim % heads or heads % groups:
            raise ValueError(f"need dim % heads == 0 and heads % groups == 0, got dim {dim}, "
                             f"heads {heads}, groups {groups}")
        if max_side is not None and max_side < 1:
            raise ValueError(f"max_side must be >= 1 or None, got {max_side}")
        self.heads, self.groups = heads, groups
        self.max_side = None if max_side is None else int(max_side)
        self.offset_range = float(offset_range)
        gc = dim // groups
        self.proj_q = nn.Conv2d(dim, dim, 1)
        self.proj_k = nn.Conv2d(dim, dim, 1)
        self.proj_v = nn.Conv2d(dim, dim, 1)
        self.proj_out = nn.Conv2d(dim, dim, 1)
        self.offset_net = nn.Sequential(
            nn.Conv2d(gc, gc, offset_kernel, offset_stride, offset_kernel // 2, groups=gc),
            LayerNorm2d(gc),
            nn.GELU(),
            nn.Conv2d(gc, 2, 1, bias=False),
        )
        if rpb_extent is not None:
            if rpb_extent < 2:
                raise ValueError(f"rpb_extent must be >= 2, got {rpb_extent}")
            self.rpb_extent = int(rpb_extent)
            span = 2 * self.rpb_extent - 1
            self.rpb = nn.Parameter(torch.zeros(groups, heads // groups, span, span))
            nn.init.trunc_normal_(self.rpb, std=0.01)
        else:
            self.rpb_extent = 0
            self.register_parameter("rpb", None)
        self._grids: dict = {}  # constant query-position grids per feature size

    def sample_points(self, q: torch.Tensor) -> torch.Tensor:
        """Sampling positions (B*groups, Hk, Wk, 2) as (x, y) in grid_sample's [-1, 1] coordinates
        (align_corners=False) for projected queries ``q`` (B, C, H, W)."""
        bsz, c, h, w = q.shape
        off = self.offset_net(q.reshape(bsz * self.groups, c // self.groups, h, w))
        hn, wn = off.shape[-2:]  # the natural grid
        hk, wk = _capped(hn, self.max_side), _capped(wn, self.max_side)
        if (hk, wk) != (hn, wn):  # cap active: read the offset field at the capped points
            off = F.interpolate(off, (hk, wk), mode="bilinear", align_corners=False)
        ys = (torch.arange(hk, dtype=q.dtype, device=q.device) + 0.5) * (2.0 / hk) - 1.0
        xs = (torch.arange(wk, dtype=q.dtype, device=q.device) + 0.5) * (2.0 / wk) - 1.0
        ref = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1)  # (Hk, Wk, 2) (x, y)
        scale = torch.tensor([2.0 / wn, 2.0 / hn], dtype=q.dtype, device=q.device)
        off = off.permute(0, 2, 3, 1).tanh() * (scale * self.offset_range)
        return (ref + off).clamp(-1.0, 1.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        bsz, c, h, w = x.shape
        g, nh, hd = self.groups, self.heads, c // self.heads
        q = self.proj_q(x)
        pos = self.sample_points(q)  # (B*g, Hk, Wk, 2)
        hk, wk = pos.shape[1:3]
        ns = hk * wk
        sampled = F.grid_sample(x.reshape(bsz * g, c // g, h, w), pos, mode="bilinear",
                                padding_mode="zeros", align_corners=False)
        sampled = sampled.reshape(bsz, c, hk, wk)
        # (.., tokens, hd) operands with a stride-1 last dim keep SDPA on its fused CPU kernel
        k = last_dim_contiguous(self.proj_k(sampled).reshape(bsz, nh, hd, ns).transpose(-1, -2))
        v = last_dim_contiguous(self.proj_v(sampled).reshape(bsz, nh, hd, ns).transpose(-1, -2))
        qh = last_dim_contiguous(q.reshape(bsz, nh, hd, h * w).transpose(-1, -2))  # (B,nh,HW,hd)
        bias = self._bias(pos, h, w) if self.rpb is not None else None
        out = F.scaled_dot_product_attention(qh, k, v, attn_mask=bias)  # (B, nh, HW, hd)
        return self.proj_out(tokens_to_map(out, h, w))

    def _query_grid(self, h: int, w: int, ns: int, unit: float, dtype: torch.dtype,
                    device: torch.device) -> torch.Tensor:
        """(H*W, Ns*2) query (x, y) positions in table units, repeated Ns times (cached)."""
        key = (h, w, ns, dtype, str(device))
        grid = self._grids.get(key)
        if grid is None:
            with constant_mode():
                ys = torch.arange(h, dtype=dtype, device=device) * unit
                xs = torch.arange(w, dtype=dtype, device=device) * unit
                q = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1)
                grid = q.reshape(h * w, 1, 2).expand(h * w, ns, 2).reshape(h * w, ns * 2)
                grid = grid.contiguous()
            if len(self._grids) > 8:
                self._grids.clear()
            self._grids[key] = grid
        return grid

    def _bias(self, pos: torch.Tensor, h: int, w: int) -> torch.Tensor:
        """(B, heads, H*W, Ns) bias read from the table at every query-to-key displacement."""
        g = self.groups
        bsz = pos.shape[0] // g
        # key and query positions in table coordinates: pixels / (extent - 1)
        unit = 1.0 / (self.rpb_extent - 1)
        size = torch.tensor([w * 0.5 * unit, h * 0.5 * unit], dtype=pos.dtype, device=pos.device)
        kn = ((pos + 1.0) * size - 0.5 * unit).reshape(bsz, g, 1, -1)  # (B, g, 1, Ns*2)
        ns = kn.shape[-1] // 2
        # key - query displacement, (B, g, HW, Ns*2) with x, y interleaved; the query grid is
        # repeated over the keys so that the subtraction runs over contiguous rows
        disp = kn - self._query_grid(h, w, ns, unit, pos.dtype, pos.device)
        grid = disp.transpose(0, 1).reshape(g, bsz * h * w, ns, 2)
        bias = F.grid_sample(self.rpb, grid, mode="bilinear", padding_mode="border",
                             align_corners=True)  # (g, heads/g, B*HW, Ns)
        bias = bias.view(g, self.heads // g, bsz, h * w, ns).permute(2, 0, 1, 3, 4)
        return bias.reshape(bsz, self.heads, h * w, ns)
