"""CP-RPN: DAT encoder + deconvolutional decoder -> 2-class corridor logits per pixel.

Input (B, 2, H, W): channel 0 the free map (1 free, 0 obstacle), channel 1 the start/goal context.
Output (B, 2, H, W) logits; class 1 is "corridor" (inside the proposed region). Any H, W works:
sides that are not multiples of 32 are padded at the bottom/right with 0 (= obstacle in channel 0,
nothing in the context) and the logits are cropped back.

Block kinds per stage (``ModelConfig.stage_types``): each stage has a string of letters repeated
over its depth; "N" neighbourhood attention, "D" deformable attention, "W" windowed MHSA,
"G" global MHSA. The DAT++ pattern, which "cpu" and "paper" use, alternates "ND" in stages 1-3
and uses "DD" in stage 4 (DAT-T++'s stage spec; "cpu-fast" and "tiny" keep it where their
depths allow). ``attention="global"`` (the paper's
"w/o DAT" ablation: a standard transformer) ignores ``stage_types``: stages before
``global_from`` use "W" (non-overlapping ``window`` x ``window`` windows, because global attention
over 120 x 120 tokens at a 480 input needs a 14,400^2 attention matrix per head), stages from
``global_from`` on use "G" (global MHSA over all tokens: 900 and 225 tokens at a 480 input).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from cprpn.errors import ConfigError
from cprpn.strict import strict_from_dict

from .dat import DATEncoder
from .decoder import Decoder

__all__ = ["CONFIGS", "CPRPN", "ModelConfig", "build_model", "config_names"]

PAD_MULTIPLE = 32  # the encoder's deepest stride
_KINDS = set("NDWG")


def _tuple4(name: str, value, kind: type) -> tuple:
    """Validate a 4-entry per-stage field and return it as a tuple."""
    try:
        out = tuple(kind(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"model config: {name} must be 4 values of type {kind.__name__}, "
                          f"got {value!r}") from exc
    if len(out) != 4:
        raise ConfigError(f"model config: {name} must have 4 entries (one per stage), "
                          f"got {value!r}")
    return out


@dataclass(frozen=True)
class ModelConfig:
    """Every hyperparameter of a CP-RPN network; a checkpoint stores this to rebuild the model."""

    in_chans: int = 2  # input channels: free map + start/goal context (+ corridor hint if 3)
    num_classes: int = 2  # output classes: 0 outside the corridor, 1 corridor
    dims: tuple[int, ...] = (32, 64, 128, 256)  # channels of stages 1-4 (strides 4, 8, 16, 32)
    depths: tuple[int, ...] = (2, 2, 4, 2)  # transformer blocks per stage
    heads: tuple[int, ...] = (1, 2, 4, 8)  # attention heads per stage (dims must divide)
    stage_types: tuple[str, ...] = ("ND", "ND", "ND", "DD")  # block kinds, cycled over depth
    window: int = 7  # neighbourhood kernel ("N"); also the window side of "W" blocks
    na_block: int = 6  # query block side of the halo neighbourhood attention (speed only)
    na_rpb: bool = True  # learned relative position bias in neighbourhood attention
    groups: tuple[int, ...] = (1, 2, 4, 8)  # deformable offset groups per stage (divide heads)
    # offset network kernel / stride per stage: with padding k // 2 a stage of side n samples
    # ceil(n / s)^2 keys, i.e. 8 x 8 at a 480 input (stage sides 120, 60, 30, 15)
    offset_kernels: tuple[int, ...] = (15, 9, 5, 3)
    offset_strides: tuple[int, ...] = (15, 8, 4, 2)
    # cap on each side of the deformable key grid (min(ceil(n / s), cap)): keeps attention linear
    # in the map area; 8 = the natural grid of every stage at a 480 input, so 480 is unchanged
    deform_max_side: int = 8
    offset_range: float = 2.0  # max offset (tanh-bounded) in natural key-grid cells (x stride px)
    deform_rpb: bool = True  # relative position bias in deformable attention
    rpb_extents: tuple[int, ...] = (120, 60, 30, 15)  # bias table reach (px of the stage), +-(n-1)
    mlp_ratio: float = 4.0  # ConvFFN hidden width / dim
    drop_path: float = 0.1  # stochastic depth of the last block (linear from 0)
    attention: str = "dat"  # "dat" (stage_types) | "global" (ablation, see module docstring)
    global_from: int = 2  # with attention="global": first stage (0-based) using global MHSA
    decoder: str = "deconv"  # "deconv" (transposed convs) | "bilinear" (ablation)
    decoder_dims: tuple[int, ...] = (64, 32, 16, 16, 8)  # decoder channels at strides 16..1
    # stride of the decoder's last map (1, 2 or 4): above 1 the decoder stops early and its
    # logits are bilinearly upsampled to the input; on a CPU the full-resolution stages are a
    # quarter of a small network's time (the fast proposers of issue 28)
    out_stride: int = 1

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        for name in ("dims", "depths", "heads", "groups", "offset_kernels", "offset_strides",
                     "rpb_extents"):
            set_(name, _tuple4(name, getattr(self, name), int))
        set_("stage_types", _tuple4("stage_types", self.stage_types, str))
        dd = tuple(int(v) for v in self.decoder_dims)
        if len(dd) != 5 or min(dd) < 1:
            raise ConfigError(f"model config: decoder_dims must be 5 positive ints (strides 16, "
                              f"8, 4, 2, 1), got {self.decoder_dims!r}")
        set_("decoder_dims", dd)
        for s in range(4):
            d, h, g = self.dims[s], self.heads[s], self.groups[s]
            if d < 1 or h < 1 or g < 1 or self.depths[s] < 1:
                raise ConfigError(f"model config: stage {s + 1} dims/heads/groups/depths must "
                                  "be positive")
            if d % h or h % g:
                raise ConfigError(f"model config: stage {s + 1}: dims ({d}) must be divisible by "
                                  f"heads ({h}) and heads by groups ({g})")
            if not self.stage_types[s] or set(self.stage_types[s]) - _KINDS:
                raise ConfigError(f"model config: stage_types[{s}] = {self.stage_types[s]!r}; "
                                  f"use letters of {''.join(sorted(_KINDS))}")
            if self.offset_kernels[s] < 1 or self.offset_kernels[s] % 2 == 0:
                raise ConfigError("model config: offset_kernels must be odd and positive")
            if self.offset_strides[s] < 1 or self.rpb_extents[s] < 2:
                raise ConfigError("model config: offset_strides >= 1 and rpb_extents >= 2")
        if self.dims[0] % 2:
            raise ConfigError("model config: dims[0] must be even (the stem halves it)")
        if isinstance(self.deform_max_side, bool) or not isinstance(self.deform_max_side, int) \
                or self.deform_max_side < 1:
            raise ConfigError(f"model config: deform_max_side must be an int >= 1, "
                              f"got {self.deform_max_side!r}")
        if self.window < 1 or self.na_block < 1:
            raise ConfigError("model config: window and na_block must be >= 1")
        if self.out_stride not in (1, 2, 4) or isinstance(self.out_stride, bool):
            raise ConfigError(f"model config: out_stride must be 1, 2 or 4, got {self.out_stride!r}")
        if self.attention not in ("dat", "global"):
            raise ConfigError(f"model config: attention must be 'dat' or 'global', "
                              f"got {self.attention!r}")
        if self.decoder not in ("deconv", "bilinear"):
            raise ConfigError(f"model config: decoder must be 'deconv' or 'bilinear', "
                              f"got {self.decoder!r}")
        if not 0 <= self.global_from <= 4:
            raise ConfigError("model config: global_from must be in 0..4")
        if not 0.0 <= self.drop_path < 1.0 or self.mlp_ratio <= 0 or self.offset_range <= 0:
            raise ConfigError("model config: need 0 <= drop_path < 1, mlp_ratio > 0, "
                              "offset_range > 0")
        if self.in_chans < 1 or self.num_classes < 2:
            raise ConfigError("model config: in_chans >= 1 and num_classes >= 2")

    def block_kinds(self) -> list[list[str]]:
        """The attention kind of every block, stage by stage (see the module docstring)."""
        out = []
        for s, depth in enumerate(self.depths):
            if self.attention == "global":
                out.append(["G" if s >= self.global_from else "W"] * depth)
            else:
                pat = self.stage_types[s]
                out.append([pat[i % len(pat)] for i in range(depth)])
        return out

    def to_dict(self) -> dict:
        """Plain dict of ints/floats/strings/lists (JSON- and torch.load(weights_only)-safe)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        """Build from a dict; unknown keys raise ConfigError instead of being ignored."""
        return strict_from_dict(cls, d, "model config")

    def replace(self, **changes) -> ModelConfig:
        """A copy with some fields changed (unknown names raise ConfigError)."""
        return ModelConfig.from_dict({**self.to_dict(), **changes})


_CPU = ModelConfig()
CONFIGS: dict[str, ModelConfig] = {
    # The shipped default, sized for training and inference on a 2-core CPU (DESIGN §4).
    "cpu": _CPU,
    # Paper-sized DAT-T++ backbone (dims 64..512, depths 2/4/18/2, heads 2..16, groups 1..8).
    "paper": ModelConfig(dims=(64, 128, 256, 512), depths=(2, 4, 18, 2), heads=(2, 4, 8, 16),
                         groups=(1, 2, 4, 8), drop_path=0.2,
                         decoder_dims=(128, 64, 32, 16, 16)),
    # Test-sized: every block kind present at depth 1, sampling grids suited to 64 x 64 inputs.
    "tiny": ModelConfig(dims=(8, 16, 32, 64), depths=(1, 1, 1, 1), heads=(1, 1, 2, 2),
                        groups=(1, 1, 1, 2), stage_types=("N", "D", "N", "D"),
                        offset_kernels=(5, 3, 3, 3), offset_strides=(4, 2, 1, 1),
                        rpb_extents=(16, 8, 4, 2), drop_path=0.0,
                        decoder_dims=(16, 8, 8, 8, 8)),
    # "cpu" with half the blocks where they cost most: one N block at stride 4 (each stride-4
    # block costs about as much as the four stride-16 ones together), ND / ND / DD after it.
    # For the <= 80 ms inference target; see benchmarks/bench_inference.py for its numbers.
    "cpu-fast": _CPU.replace(depths=(1, 2, 2, 2), stage_types=("N", "ND", "ND", "DD")),
    # "cpu" plus the coarse cost-to-go hint as a third input channel (cprpn.data.hint): the
    # generalisation model (fine-tuned from "cpu" weights via widen_input).
    "cpu-hint": _CPU.replace(in_chans=3),
    # The fast model (the shipped weights' config): "cpu-hint" with 6 of its 10 blocks (N / D / ND / DD; the
    # stride-4 stage, a quarter of the time, keeps one block), trained at 0.2 m per network pixel
    # (a 480 px forest is a 120 px view). Deformable strides 4 / 2 / 1 / 1 give every
    # deformable stage about 8 x 8 sampled keys at that view (the cap keeps larger views linear).
    # Same widths as "cpu-hint", so its weights seed it (cprpn.models.checkpoint.shrink_depth).
    "cpu-lite": _CPU.replace(in_chans=3, depths=(1, 1, 2, 2), stage_types=("N", "D", "ND", "DD"),
                             offset_strides=(4, 2, 1, 1)),
    # The fast proposer (issue 28): a quarter of "cpu-lite"'s widths, one block per stage, all
    # deformable (no halo gathers at stride 4), offset kernels 7 / 5 / 3 / 3, and the decoder
    # stopping at stride 2 (logits upsampled): measured ~5x cheaper than "cpu-lite" on a 128 px
    # view (benchmarks/bench_inference.py); trained by distillation from it (--teacher).
    "cpu-nano": _CPU.replace(in_chans=3, dims=(16, 32, 64, 128), depths=(1, 1, 1, 1),
                             heads=(1, 1, 2, 4), groups=(1, 1, 2, 4),
                             stage_types=("D", "D", "D", "D"), offset_kernels=(7, 5, 3, 3),
                             offset_strides=(4, 2, 1, 1), decoder_dims=(32, 16, 8, 8, 8),
                             out_stride=2, drop_path=0.0),
    # Ablations of the paper's Table III, each one switch away from "cpu".
    "cpu-global": _CPU.replace(attention="global"),  # standard transformer instead of DAT
    "cpu-bilinear": _CPU.replace(decoder="bilinear"),  # no transposed convolutions
}
CONFIGS["tiny-global"] = CONFIGS["tiny"].replace(attention="global", window=4)
CONFIGS["tiny-bilinear"] = CONFIGS["tiny"].replace(decoder="bilinear")
CONFIGS["tiny-hint"] = CONFIGS["tiny"].replace(in_chans=3)


def config_names() -> list[str]:
    return list(CONFIGS)


def resolve_config(config: str | ModelConfig | dict) -> ModelConfig:
    """A config name, a ModelConfig or a dict of fields -> ModelConfig (ConfigError if bad)."""
    if isinstance(config, ModelConfig):
        return config
    if isinstance(config, str):
        if config not in CONFIGS:
            raise ConfigError(f"unknown model config {config!r}; choose one of: "
                              f"{', '.join(CONFIGS)}")
        return CONFIGS[config]
    if isinstance(config, dict):
        return ModelConfig.from_dict(config)
    raise ConfigError(f"model config must be a name, a ModelConfig or a dict, "
                      f"got {type(config).__name__}")


class CPRPN(nn.Module):
    """The corridor-proposal network. ``config`` is the ModelConfig it was built from."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = DATEncoder(config)
        self.decoder = Decoder(config.dims, config.decoder_dims, config.in_chans,
                               config.num_classes, config.decoder, config.out_stride)

    def _check(self, x: torch.Tensor) -> None:
        if not isinstance(x, torch.Tensor) or x.dim() != 4 or x.shape[1] != self.config.in_chans:
            shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            raise ConfigError(f"CP-RPN expects a (B, {self.config.in_chans}, H, W) float tensor, "
                              f"got {shape}")
        if not x.is_floating_point():
            raise ConfigError(f"CP-RPN expects a float tensor, got {x.dtype}")

    @staticmethod
    def pad(x: torch.Tensor) -> torch.Tensor:
        """Zero-pad bottom/right to multiples of 32 (0 = obstacle in channel 0, 0 in context)."""
        h, w = x.shape[-2:]
        ph, pw = -h % PAD_MULTIPLE, -w % PAD_MULTIPLE
        return F.pad(x, (0, pw, 0, ph)) if ph or pw else x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 2, H, W) float -> (B, 2, H, W) logits, for any H, W."""
        self._check(x)
        h, w = x.shape[-2:]
        return self.forward_padded(self.pad(x))[..., :h, :w]

    def forward_padded(self, x: torch.Tensor) -> torch.Tensor:
        """Forward on an input whose sides are already multiples of 32 (what exporters trace).

        Maps run in channels-last memory: 2-3x faster convolutions and LayerNorms on CPU."""
        x = x.contiguous(memory_format=torch.channels_last)
        logits = self.decoder(self.encoder(x), x)
        if self.config.out_stride > 1:
            logits = F.interpolate(logits, size=tuple(x.shape[-2:]), mode="bilinear",
                                   align_corners=False)
        return logits

    def forward_features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The four encoder stage outputs (strides 4, 8, 16, 32) of the padded input."""
        self._check(x)
        return self.encoder(self.pad(x).contiguous(memory_format=torch.channels_last))


def build_model(config: str | ModelConfig | dict = "cpu") -> CPRPN:
    """Build a freshly initialised CP-RPN from a config name, ModelConfig or dict of fields
    (fields a dict leaves out take the ModelConfig defaults, which are the "cpu" config)."""
    return CPRPN(resolve_config(config))
