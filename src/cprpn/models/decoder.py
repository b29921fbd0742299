"""U-Net-style decoder: doubles resolution five times, from stride 32 back to the input.

Stride 32 -> 16 -> 8 -> 4: upsample, concatenate the encoder feature of that stride, fuse with
3x3 conv + BatchNorm + GELU. Stride 4 -> 2 -> 1: upsample, then a depthwise-separable 3x3 conv
(depthwise 3x3, pointwise 1x1) + BatchNorm + GELU; at full resolution the network input itself
(the free map and the start/goal context) is concatenated before that conv, so that obstacle
boundaries are available exactly. A 1x1 conv gives the logits. Separable convs at the two
finest strides keep the decoder cheap: a full 3x3 conv there costs more than the whole
stride-16 and stride-8 fusion (0.3 of 0.7 GMAC at 480 x 480 with the "cpu" widths).

``out_stride`` 2 or 4 stops the decoder at that stride (the head then reads the stride-2 map,
or the stride-4 fusion; no full-resolution input concatenation); the model upsamples its logits.

``mode="deconv"`` upsamples with ConvTranspose2d(kernel 2, stride 2) (the paper's decoder);
``mode="bilinear"`` (the ablation) with a 1x1 conv followed by bilinear interpolation, which has
the same channel mixing and the same cost but a fixed, non-learned upsampling kernel.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["Decoder"]


class ConvBNAct(nn.Sequential):
    """3x3 conv (no bias) + BatchNorm + GELU: the decoder's fusion unit (foldable at inference)."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout),
                         nn.GELU())


class SepConvBNAct(nn.Sequential):
    """Depthwise 3x3 + pointwise 1x1 (no bias) + BatchNorm + GELU, for the full-resolution maps."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(nn.Conv2d(cin, cin, 3, padding=1, groups=cin),
                         nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.GELU())


class Up2(nn.Module):
    """Double the resolution: learned transposed conv, or 1x1 conv + bilinear interpolation."""

    def __init__(self, cin: int, cout: int, mode: str) -> None:
        super().__init__()
        self.mode = mode
        if mode == "deconv":
            self.up = nn.ConvTranspose2d(cin, cout, 2, stride=2)
        elif mode == "bilinear":
            self.up = nn.Conv2d(cin, cout, 1)
        else:
            raise ValueError(f"unknown decoder mode {mode!r}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.mode == "deconv":
            return self.up(x)
        # a 1x1 conv commutes with bilinear interpolation; doing it first is 4x cheaper
        return F.interpolate(self.up(x), scale_factor=2.0, mode="bilinear", align_corners=False)


class Decoder(nn.Module):
    """Encoder features at strides 4/8/16/32 (+ the network input) -> logits at full resolution.

    ``dims`` are the encoder dims; ``dec_dims`` the decoder channels at strides 16, 8, 4, 2, 1.
    """

    def __init__(self, dims: tuple[int, ...], dec_dims: tuple[int, ...], in_chans: int,
                 num_classes: int, mode: str = "deconv", out_stride: int = 1) -> None:
        super().__init__()
        self.out_stride = out_stride
        self.ups = nn.ModuleList()
        self.fuses = nn.ModuleList()
        cin = dims[3]
        for i, skip in enumerate((dims[2], dims[1], dims[0])):  # strides 16, 8, 4
            self.ups.append(Up2(cin, dec_dims[i], mode))
            self.fuses.append(ConvBNAct(dec_dims[i] + skip, dec_dims[i]))
            cin = dec_dims[i]
        if out_stride <= 2:
            self.up2 = Up2(cin, dec_dims[3], mode)  # stride 2
            self.conv2 = SepConvBNAct(dec_dims[3], dec_dims[3])
            cin = dec_dims[3]
        if out_stride == 1:
            self.up1 = Up2(dec_dims[3], dec_dims[4], mode)  # stride 1
            self.conv1 = SepConvBNAct(dec_dims[4] + in_chans, dec_dims[4])
            cin = dec_dims[4]
        self.head = nn.Conv2d(cin, num_classes, 1)

    def forward(self, feats: list[torch.Tensor], image: torch.Tensor) -> torch.Tensor:
        x = feats[3]  # (B, d3, H/32, W/32)
        for up, fuse, skip in zip(self.ups, self.fuses, (feats[2], feats[1], feats[0])):
            x = fuse(torch.cat([up(x), skip], dim=1))  # (B, dec_i, 2x size)
        if self.out_stride <= 2:
            x = self.conv2(self.up2(x))  # (B, dec_3, H/2, W/2)
        if self.out_stride == 1:
            x = self.conv1(torch.cat([self.up1(x), image], dim=1))  # (B, dec_4, H, W)
        return self.head(x)  # (B, num_classes, H / out_stride, W / out_stride)
