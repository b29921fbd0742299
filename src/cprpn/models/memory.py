"""Peak-memory estimate of one CP-RPN forward pass, and the guard that refuses oversized inputs.

Why: a map too large for the machine used to end in an allocation traceback deep inside
attention (or an OOM kill). ``InferenceSession`` now asks :func:`check_inference_memory` first
and refuses such an input with one line (``ResourceLimitError``) before allocating anything.

The estimate is ``runtime + weights + scale * bytes_per_pixel(config) * padded area * batch``.
With deformable attention's capped key grid every term is linear in the area (the largest
ones: the neighbourhood-attention masks and caches of stride 4, the deformable query grids and
bias, the FFN hidden maps, and the decoder's full-resolution maps); ``_activation_floats``
counts them per input pixel from the config, so other configs scale sensibly. ``_RUNTIME_BYTES``
and ``_SCALE`` are fitted to the peak RSS (VmHWM) of the shipped "cpu" model measured by
benchmarks/bench_scaling_inference.py at 480-3840 px sides (the estimate came out at
0.88-1.03x the measured peaks there, see that script's est/meas column).
"""
from __future__ import annotations

import math
import os

import torch

from cprpn.errors import ConfigError, ResourceLimitError

from .cprpn import CPRPN, PAD_MULTIPLE, ModelConfig
from .layers.deformable import key_grid_side

__all__ = ["DEFAULT_MAX_INFERENCE_BYTES", "MAX_BYTES_ENV", "check_inference_memory",
           "estimate_peak_bytes", "max_inference_bytes", "parse_bytes"]

GiB = 2 ** 30
# well under the RAM of a small robot computer (and of the 23 GB machine that measured it):
# the shipped model at a 2880 x 2880 input is estimated at 3.1 GiB, at 3840 x 3840 5.3 GiB
DEFAULT_MAX_INFERENCE_BYTES = 4 * GiB
MAX_BYTES_ENV = "CPRPN_MAX_INFERENCE_BYTES"
# fitted to the "cpu" model's measured peaks (see the module docstring): the process's memory
# besides the weights and activations (interpreter, torch, numpy, thread pools, oneDNN caches),
# and measured / counted activation bytes (not every counted tensor is live at the peak)
_RUNTIME_BYTES = 420 * 2 ** 20
_SCALE = 0.78
_UNITS = {"": 1, "K": 2 ** 10, "M": 2 ** 20, "G": GiB, "T": 2 ** 40}  # binary, as free -h


def _activation_floats(config: ModelConfig, h: int, w: int) -> float:
    """float32 values held per padded input pixel at the peak of a forward (see module doc)."""
    persistent = 0.0  # caches that live through the whole forward
    transient = 0.0  # the largest working set of one block / decoder step
    skips = 0.0  # stage outputs kept for the decoder
    for s, kinds in enumerate(config.block_kinds()):
        stride = 2 ** (s + 2)
        f = 1.0 / stride ** 2  # stage pixels per input pixel
        c, nh, g = config.dims[s], config.heads[s], config.groups[s]
        hidden = round(c * config.mlp_ratio)
        side = config.na_block + config.window - 1  # halo region side of neighbourhood attention
        k, st, cap = config.offset_kernels[s], config.offset_strides[s], config.deform_max_side
        ns = key_grid_side(h // stride, k, st, cap) * key_grid_side(w // stride, k, st, cap)
        if "N" in kinds:
            persistent += f * side ** 2  # border mask of the halo plan, shared per size
        work = 4.0 * hidden + 4.0 * c  # ConvFFN hidden maps + the residual stream
        for kind in kinds:
            if kind == "N":
                persistent += f * nh * side ** 2  # the block's bias + mask cache
                work = max(work, 6.0 * c + 2.0 * c * side ** 2 / config.na_block ** 2)
            elif kind == "D":
                persistent += f * 2.0 * ns  # the block's cached query grid
                work = max(work, 2.0 * ns * g + 2.0 * nh * ns + 4.0 * c)
            else:  # "W" / "G" (ablations): qkv and output; SDPA's CPU kernel works in key
                # chunks, so even global attention's memory is linear (its time is not)
                work = max(work, 5.0 * c)
        transient = max(transient, f * work)
        skips += f * 2.0 * c
    d1, cin, ncls = config.decoder_dims[4], config.in_chans, config.num_classes
    # full resolution: up-sampled map, concat with the input, its depthwise conv, pointwise conv,
    # BatchNorm, GELU, logits, plus the padded input (two layouts) and the probabilities
    decoder = 3.0 * (d1 + cin) + 3.0 * d1 + 2.0 * cin + 3.0 * ncls
    return persistent + max(transient, decoder) + skips


def _weight_bytes(config: ModelConfig) -> int:
    """Parameter bytes of the model (counted by building it on the meta device: no memory)."""
    with torch.device("meta"):
        model = CPRPN(config)
    return 4 * sum(p.numel() for p in model.parameters())


_WEIGHTS: dict[ModelConfig, int] = {}


def estimate_peak_bytes(config: ModelConfig, h: int, w: int, batch: int = 1) -> int:
    """Estimated peak resident memory (bytes) of the process for a forward pass of an
    InferenceSession on a (batch, C, h, w) input (sides padded to multiples of 32)."""
    if min(h, w, batch) < 1:
        raise ConfigError(f"estimate_peak_bytes needs positive sizes, got {batch} x {h} x {w}")
    ph = -(-int(h) // PAD_MULTIPLE) * PAD_MULTIPLE
    pw = -(-int(w) // PAD_MULTIPLE) * PAD_MULTIPLE
    if config not in _WEIGHTS:
        _WEIGHTS[config] = _weight_bytes(config)
    act = 4.0 * _activation_floats(config, ph, pw) * ph * pw * int(batch)
    # weights twice: the model and the session's channels-last copy
    return int(_RUNTIME_BYTES + 2 * _WEIGHTS[config] + _SCALE * act)


def parse_bytes(value: int | str, what: str = "memory limit") -> int:
    """A byte count from an int or a string such as "4G", "512M", "4GiB", "1073741824"."""
    if isinstance(value, bool):
        raise ConfigError(f"{what} must be a byte count, got {value!r}")
    if isinstance(value, int):
        n = value
    else:
        text = str(value).strip().upper().removesuffix("B").removesuffix("I")
        unit = text[-1] if text and text[-1] in _UNITS else ""
        try:
            n = int(float(text[: len(text) - len(unit)]) * _UNITS[unit])
        except (ValueError, OverflowError):
            raise ConfigError(f"{what} {value!r} is not a byte count (use e.g. 4G, 512M or a "
                              "number of bytes)") from None
    if n < 1:
        raise ConfigError(f"{what} must be positive, got {value!r}")
    return n


def max_inference_bytes(value: int | str | None = None) -> int:
    """The limit in force: ``value`` if given, else $CPRPN_MAX_INFERENCE_BYTES, else
    ``DEFAULT_MAX_INFERENCE_BYTES``."""
    if value is not None:
        return parse_bytes(value)
    env = os.environ.get(MAX_BYTES_ENV, "").strip()
    return parse_bytes(env, MAX_BYTES_ENV) if env else DEFAULT_MAX_INFERENCE_BYTES


def _human(n: float) -> str:
    if n >= GiB / 10:
        return f"{n / GiB:.1f} GiB"
    return f"{n / 2 ** 20:.0f} MiB" if n >= 2 ** 20 else f"{int(n)} bytes"


def check_inference_memory(config: ModelConfig, h: int, w: int, batch: int,
                           limit: int) -> int:
    """The estimate for this input; ResourceLimitError (one line) when it exceeds ``limit``."""
    est = estimate_peak_bytes(config, h, w, batch)
    if est > limit:
        size = f"{h} x {w}" if batch == 1 else f"{batch} x {h} x {w}"
        raise ResourceLimitError(
            f"CP-RPN inference on a {size} px input needs about {_human(est)} of memory, above "
            f"the limit of {_human(limit)}; use a smaller map, or raise the limit "
            f"({MAX_BYTES_ENV}={math.ceil(est / GiB)}G or InferenceSession(max_bytes=...))")
    return est
