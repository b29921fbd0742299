"""MPNet (Qureshi et al.) as MPT adapted it to 2-D maps, at a CPU size: the model and its loss.

The network maps (map encoding, current state, goal) to the next state. Layout follows MPT's
``mpnet/`` adaptation (``../shared/BASELINES.md`` §3.2): a small CNN on the map channel only
(conv 7x7 -> max-pool 3 -> PReLU, conv 5x5 -> max-pool 3 -> PReLU, conv 3x3 -> max-pool 3 ->
PReLU, no padding), trained jointly with the planning MLP (PReLU, dropout p = 0.5 after every
hidden layer but the last, linear output, then Tanh). States are view pixels scaled to [-1, 1].

Deviations from the published recipe, and why:

- An adaptive max-pool to ``grid`` x ``grid`` cells ends the encoder (MPT flattens 32x16x16 =
  8192 features at 480², 10.5 M weights in the MLP's first layer alone). It keeps the shipped file
  a few MB, and it makes the encoder accept any view size (planning views are not always 240²).
- Fewer, narrower MLP layers (``hidden``; the original runs 1280 -> ... -> 32 over 11 layers).
- Targets: our ground truth is an any-angle path with few corners, not RRT* waypoints. It is
  resampled into waypoints (:func:`resample_path`): every corner kept, each segment cut into equal
  pieces of at most ``waypoint_spacing_px`` (10 view px = 1 m at the 0.1 m/px view).
- Optimiser (``TRAIN_RECIPE``, read by :mod:`cprpn.baselines.train`): the published recipe is
  Adagrad lr 1e-4 over 70 epochs; in a CPU budget of minutes it barely moves (Adagrad's step is
  bounded by its lr), so we train with Adam lr 1e-3, constant. Batch: 8 paths, i.e. ~100-250
  (waypoint, goal) samples, the order of MPNet's batch of 100 samples.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from itertools import pairwise

import numpy as np
import torch
from torch import nn

from cprpn.errors import ConfigError
from cprpn.strict import strict_from_dict

NAME = "mpnet"
NEEDS_PATH = True  # training items must carry the GT path (waypoint targets)

DEFAULT_CONFIG: dict = {
    "channels": [8, 16, 32], "kernels": [7, 5, 3], "pool": 3, "grid": 6,
    "hidden": [512, 256, 256, 128, 64, 32], "dropout": 0.5,
    "waypoint_spacing_px": 10.0,
}
TINY_CONFIG: dict = {
    "channels": [4, 8, 8], "kernels": [7, 5, 3], "pool": 3, "grid": 2,
    "hidden": [32, 16], "dropout": 0.5,
    "waypoint_spacing_px": 10.0,
}
# the training loop's recipe (cprpn.baselines.train); the published one is Adagrad lr 1e-4
TRAIN_RECIPE = {"optimizer": "adam", "lr": 1e-3, "betas": (0.9, 0.999), "eps": 1e-8,
                "schedule": "constant", "warmup_steps": 0, "batch_size": 8}


@dataclass(frozen=True)
class MPNetConfig:
    channels: tuple[int, ...] = (8, 16, 32)  # encoder conv widths (MPT: 8, 16, 32)
    kernels: tuple[int, ...] = (7, 5, 3)     # encoder conv kernel sizes, unpadded (MPT: 7, 5, 3)
    pool: int = 3                            # max-pool size and stride after each conv (MPT: 3)
    grid: int = 6                            # adaptive max-pool output side before the MLP (deviation)
    hidden: tuple[int, ...] = (512, 256, 256, 128, 64, 32)  # MLP hidden widths (MPT: 1280 ... 32)
    dropout: float = 0.5                     # after every hidden layer but the last (MPNet: p = 0.5)
    waypoint_spacing_px: float = 10.0        # longest step between training waypoints, view px

    def __post_init__(self) -> None:
        for key in ("channels", "kernels", "hidden"):
            val = tuple(getattr(self, key))
            if not val or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in val):
                raise ConfigError(f"mpnet config: {key} must be a non-empty list of positive integers")
            object.__setattr__(self, key, val)
        if len(self.channels) != len(self.kernels):
            raise ConfigError("mpnet config: channels and kernels must have the same length")
        if self.pool < 1 or self.grid < 1:
            raise ConfigError("mpnet config: pool and grid must be >= 1")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"mpnet config: dropout must be in [0, 1), got {self.dropout}")
        if not self.waypoint_spacing_px > 0:
            raise ConfigError("mpnet config: waypoint_spacing_px must be positive")

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def make_config(config: dict | MPNetConfig | None) -> MPNetConfig:
    """The typed config of a dict (unknown keys rejected); None gives DEFAULT_CONFIG."""
    if isinstance(config, MPNetConfig):
        return config
    return strict_from_dict(MPNetConfig, dict(DEFAULT_CONFIG if config is None else config), "mpnet config")


class MPNet(nn.Module):
    """Map encoder + planning MLP. ``encode`` runs once per map; ``step`` once per predicted state."""

    def __init__(self, config: MPNetConfig) -> None:
        super().__init__()
        self.config = config
        layers: list[nn.Module] = []
        c_in = 1
        for c_out, k in zip(config.channels, config.kernels, strict=True):
            layers += [nn.Conv2d(c_in, c_out, k), nn.MaxPool2d(config.pool), nn.PReLU()]
            c_in = c_out
        layers += [nn.AdaptiveMaxPool2d(config.grid), nn.Flatten()]
        self.encoder = nn.Sequential(*layers)
        mlp: list[nn.Module] = []
        width = c_in * config.grid * config.grid + 4  # (encoding, current, goal)
        for i, h in enumerate(config.hidden):
            mlp += [nn.Linear(width, h), nn.PReLU()]
            if i < len(config.hidden) - 1:
                mlp.append(nn.Dropout(config.dropout))
            width = h
        mlp += [nn.Linear(width, 2), nn.Tanh()]
        self.mlp = nn.Sequential(*mlp)
        self.min_input_side = min_input_side(config)

    def encode(self, free: torch.Tensor) -> torch.Tensor:
        """(B, 1, H, W) free map (1 = free) -> (B, F) encoding; H, W >= ``min_input_side``."""
        return self.encoder(free)

    def step(self, encoding: torch.Tensor, current: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(N, F), (N, 2), (N, 2) in [-1, 1] -> (N, 2) next state in [-1, 1]."""
        return self.mlp(torch.cat([encoding, current, goal], dim=1))

    def forward(self, free: torch.Tensor, current: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.step(self.encode(free), current, goal)


def min_input_side(config: MPNetConfig) -> int:
    """Smallest view side the unpadded convs and pools accept (smaller views get blocked padding)."""
    def out(n: int) -> int:
        for k in config.kernels:
            n = (n - k + 1) // config.pool
        return n
    n = 1
    while out(n) < 1:
        n += 1
    return n


def build_model(config: dict | None = None) -> MPNet:
    """An MPNet from a config dict (DEFAULT_CONFIG when None)."""
    return MPNet(make_config(config))


# -- targets -----------------------------------------------------------------------------------
def resample_path(path, spacing: float) -> np.ndarray:
    """(M, 2) waypoints of a polyline: every vertex kept, each segment cut into equal pieces of at
    most ``spacing``. Keeping the corners keeps every step on the GT path (no chord cuts a
    corner); consecutive duplicate vertices are dropped (a start == goal path gives one waypoint)."""
    if not spacing > 0:
        raise ConfigError(f"waypoint spacing must be positive, got {spacing}")
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        return p
    keep = np.r_[True, np.any(np.diff(p, axis=0) != 0, axis=1)]
    p = p[keep]
    out = [p[:1]]
    for a, b in pairwise(p):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / spacing - 1e-9))
        t = np.arange(1, n + 1, dtype=float)[:, None] / n
        out.append(a + t * (b - a))
    out[-1][-1] = p[-1]  # exactly the last vertex, no rounding
    return np.concatenate(out)


def normalise(points, shape: tuple[int, int]) -> np.ndarray:
    """(x, y) view pixels -> [-1, 1] (the view's outer pixel edges map to -1 and +1)."""
    h, w = shape
    p = np.asarray(points, dtype=float)
    return np.stack([(p[..., 0] + 0.5) / w * 2 - 1, (p[..., 1] + 0.5) / h * 2 - 1], axis=-1)


def denormalise(units, shape: tuple[int, int]) -> np.ndarray:
    """Inverse of :func:`normalise`."""
    h, w = shape
    u = np.asarray(units, dtype=float)
    return np.stack([(u[..., 0] + 1) / 2 * w - 0.5, (u[..., 1] + 1) / 2 * h - 0.5], axis=-1)


def training_loss(model: MPNet, items: list[dict], rng: np.random.Generator
                  ) -> tuple[torch.Tensor, dict[str, float]]:
    """MSE of the next waypoint, averaged per path and summed over the batch (MPT's ``train_mpnet``).

    Every step (waypoint m, goal) -> waypoint m+1 of every item's resampled path is one sample;
    the map is encoded once per item. ``rng`` is unused: MPNet trains on all steps, in order.
    """
    del rng
    cfg = model.config
    maps, cur, nxt, goals, owner = [], [], [], [], []
    for it in items:
        if "path" not in it:
            raise ConfigError("MPNet trains on GT paths: open the dataset with with_path=True")
        shape = tuple(it["input"].shape[-2:])
        path = np.asarray(it["path"], dtype=float).reshape(-1, 2).copy()
        if len(path) == 0:
            continue
        path[0], path[-1] = np.asarray(it["start"], float), np.asarray(it["goal"], float)
        wp = normalise(resample_path(path, cfg.waypoint_spacing_px), shape)
        if len(wp) < 2:
            continue  # start == goal: nothing to predict
        k = len(maps)
        maps.append(it["input"][0:1].float())
        cur.append(wp[:-1])
        nxt.append(wp[1:])
        goals.append(np.repeat(wp[-1:], len(wp) - 1, axis=0))
        owner.append(np.full(len(wp) - 1, k))
    if not maps:
        zero = sum(p.sum() for p in model.parameters()) * 0.0
        return zero, {"mse": 0.0, "paths": 0.0, "waypoints": 0.0}
    if len({tuple(m.shape) for m in maps}) == 1:
        enc = model.encode(torch.stack(maps))                       # (B, F)
    else:
        enc = torch.cat([model.encode(m[None]) for m in maps])
    idx = torch.from_numpy(np.concatenate(owner))                    # (N,)
    pred = model.step(enc[idx], _cat(cur), _cat(goals))              # (N, 2)
    se = ((pred - _cat(nxt)) ** 2).mean(dim=1)                       # (N,)
    counts = torch.bincount(idx, minlength=len(maps)).float()
    per_path = torch.zeros(len(maps), dtype=se.dtype).index_add(0, idx, se) / counts
    loss = per_path.sum()
    return loss, {"mse": float(per_path.mean().detach()), "paths": float(len(maps)),
                  "waypoints": float(len(idx))}


def _cat(arrays: list[np.ndarray]) -> torch.Tensor:
    return torch.from_numpy(np.concatenate(arrays)).float()
