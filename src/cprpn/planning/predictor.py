"""The predictor: trained weights -> corridor probability for a planning problem.

One job: turn (free mask, start, goal) into a corridor probability on the network's view of the
map (:mod:`cprpn.data.rescale`: the map at the metres per pixel the network was trained at, the
longer side capped, coarser still when the memory estimate says so). It records what the network
was trained on (metres per pixel, robot inflation, input cap) and the region rule tuned with the
weights, read from the checkpoint's typed ``planning`` field (:class:`PlanningMeta`), so every
user of the weights (learned planner, bench, eval scripts, demo, services) applies them the same
way. Loading happens once, in the constructor.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cprpn.data.encoding import encode_input
from cprpn.data.rescale import (STRICT_SHARE, VIEW_SHARE, free_share, network_factor, network_shape, share_at_least,
                                to_network_point)
from cprpn.errors import ConfigError, WeightsError
from cprpn.maps.forest import MAP_SIZE_PX, RESOLUTION_M, ROBOT_RADIUS_M
from cprpn.maps.grid import Point
from cprpn.maps.io import DEFAULT_IMAGE_RESOLUTION
from cprpn.planning.problem import Problem
from cprpn.planning.region_rule import RegionRule, rule_from_dict

DEFAULT_THREADS = 1  # intra-op threads of inference: robust beside other busy processes (README)
DEFAULT_MAX_INPUT_SIDE = 1024  # px: the longest side the network sees unless the weights say otherwise
DEFAULT_VIEW_GROWTH = 1.0      # the view grows linearly with the map (at the training resolution) up to the cap
DEFAULT_MAX_COARSENING = math.inf  # no floor on the view's resolution: the cap always wins
FLOOR_SIDE_RATIO = 2.0         # the resolution floor grows the view to at most this x the cap
_COARSEN = 1.25                # factor by which the view shrinks while the memory estimate is too big
_SNAP_LOSS = 0.05              # a view side may shrink this much to land on the network's padding multiple


@dataclass(frozen=True)
class PlanningMeta:
    """The checkpoint's ``planning`` field: how a planner should use these weights.

    ``resolution_m``: metres per *network* pixel the weights were trained at (forests at their own
    0.05 m; a model trained on 2x downsampled forests has 0.1). ``inflation_m``: the robot radius
    of the training maps (0.1 m). ``max_input_side``: the longest side the network is shown.
    ``view_growth``: how the view's side grows with the map's beyond a training-size map (see
    :func:`view_factor`; 1 = linearly, at ``resolution_m``, up to the cap).
    ``max_coarsening``: the cap never makes the view coarser than this many times
    ``resolution_m`` (a map already coarser is seen at its own pixels), as long as the view stays
    within FLOOR_SIDE_RATIO x the cap; inf = no floor.
    ``region_rule``: the rule tuned on validation problems. ``rule_selection``: free-form record
    of how the rule was chosen (a sweep), for the model card.
    """

    resolution_m: float = RESOLUTION_M
    inflation_m: float = ROBOT_RADIUS_M
    max_input_side: int = DEFAULT_MAX_INPUT_SIDE
    view_growth: float = DEFAULT_VIEW_GROWTH
    max_coarsening: float = DEFAULT_MAX_COARSENING
    region_rule: RegionRule = field(default_factory=lambda: rule_from_dict(None))
    rule_selection: dict = field(default_factory=dict)

    _KEYS = ("resolution_m", "inflation_m", "max_input_side", "view_growth", "max_coarsening", "region_rule",
             "rule_selection")

    @classmethod
    def from_dict(cls, d: dict | None) -> PlanningMeta:
        d = dict(d or {})
        unknown = set(d) - set(cls._KEYS)
        if unknown:
            raise ConfigError(f"unknown keys in the checkpoint's planning field: {sorted(unknown)}")
        side = int(d.get("max_input_side", DEFAULT_MAX_INPUT_SIDE))
        res = float(d.get("resolution_m", RESOLUTION_M))
        growth = float(d.get("view_growth", DEFAULT_VIEW_GROWTH))
        coarsening = d.get("max_coarsening")  # None (JSON has no inf): no floor
        coarsening = DEFAULT_MAX_COARSENING if coarsening is None else float(coarsening)
        if side < 32 or not res > 0 or not 0 < growth <= 1 or not coarsening >= 1:
            raise ConfigError(f"planning field: max_input_side must be >= 32, resolution_m > 0, "
                              f"view_growth in (0, 1] and max_coarsening >= 1, got {side}, {res}, {growth}, "
                              f"{coarsening}")
        return cls(resolution_m=res, inflation_m=float(d.get("inflation_m", ROBOT_RADIUS_M)),
                   max_input_side=side, view_growth=growth, max_coarsening=coarsening,
                   region_rule=rule_from_dict(d.get("region_rule")),
                   rule_selection=dict(d.get("rule_selection") or {}))

    @property
    def max_view_side(self) -> float:
        """The longest view side any look may use (the floor's and the second look's bound)."""
        return max_view_side(self.max_input_side)

    def to_dict(self) -> dict:
        return {"resolution_m": self.resolution_m, "inflation_m": self.inflation_m,
                "max_input_side": self.max_input_side, "view_growth": self.view_growth,
                "max_coarsening": self.max_coarsening if math.isfinite(self.max_coarsening) else None,
                "region_rule": self.region_rule.to_dict(),
                "rule_selection": self.rule_selection}


def trained_resolution_m(net_scale) -> float:
    """Metres per network pixel of weights trained with ``--net-scale LO HI`` (None: no rescale):
    the training maps' 0.05 m times LO, the factor validation runs at. CP-RPN and the baselines
    record it in their checkpoints from here."""
    return RESOLUTION_M * float((net_scale or (1.0, 1.0))[0])


@dataclass
class NetworkView:
    """The problem as the network sees it (see cprpn.data.rescale)."""

    free: np.ndarray               # (h, w) bool at network resolution
    start: Point                   # in network pixels
    goal: Point
    factor: float                  # map pixels per network pixel (>= 1)
    map_shape: tuple[int, int]     # (H, W) of the map the view came from
    strict: np.ndarray | None = None  # (h, w) bool: free only where all the map under it is


def max_view_side(max_input_side: int) -> float:
    """FLOOR_SIDE_RATIO x the cap: the longest side the resolution floor may grow a view to."""
    return FLOOR_SIDE_RATIO * max_input_side


def view_factor(problem: Problem, resolution_m: float, max_input_side: int | None,
                view_growth: float = DEFAULT_VIEW_GROWTH,
                max_coarsening: float = DEFAULT_MAX_COARSENING) -> float:
    """Map pixels per network pixel for a network trained at ``resolution_m`` m/px whose input
    is capped at ``max_input_side``: one rule for every learned model (CP-RPN and the learned
    baselines). A bare mask of unknown resolution is taken to be at 0.05 m/px, like a bare image.

    ``view_growth`` g < 1: beyond the view of a training-size map (v0 = the 480 px forests at
    ``resolution_m``), a map whose view would be v px wide is seen at v0 * (v / v0) ** g px,
    i.e. a little coarser than ``resolution_m``, until the cap. Why: exact search costs grow with
    the map's area, so on mid-size maps (1920 px) the network's view must grow more slowly than
    the map for the learned planner to stay within reach of A*, while large ones (3840 px and up)
    reach the cap either way, where the view needs every pixel it can have to keep gaps open.

    ``max_coarsening`` m: the cap yields where it would show the map coarser than m x
    ``resolution_m`` (a map already coarser than that is seen at its own pixels), up to
    FLOOR_SIDE_RATIO x the cap. Why: gaps narrower than half a view pixel vanish, so beyond some
    coarseness the corridor goes round clusters of obstacles a robot can pass between, and thin
    walls vanish (1 m/cell game maps at factor 1.6); the second, hard bound keeps the cost of
    one forward bounded on any map (a 7680² forest: 640², where the cap alone gave 320²).
    """
    res = problem.resolution if problem.resolution is not None else DEFAULT_IMAGE_RESOLUTION
    k = network_factor(problem.shape, res, resolution_m, max_input_side)
    if view_growth < 1.0:
        v0 = MAP_SIZE_PX * RESOLUTION_M / resolution_m  # the training maps' view side
        v = max(problem.shape) * res / resolution_m     # this map's view side at resolution_m
        if v > v0:
            k = max(k, max(problem.shape) / (v0 * (v / v0) ** view_growth))
    if math.isfinite(max_coarsening):
        floor = max(1.0, max_coarsening * resolution_m / res)
        if max_input_side:
            floor = max(floor, max(problem.shape) / max_view_side(max_input_side))
        k = min(k, floor)
    return k


def view_at(problem: Problem, k: float) -> NetworkView:
    """``problem`` downsampled by factor ``k`` (see cprpn.data.rescale): free mask and points."""
    shape = network_shape(problem.shape, k)
    share = free_share(problem.free, shape)  # one area pass for both views
    free, strict = share_at_least(share, VIEW_SHARE), share_at_least(share, STRICT_SHARE)
    s = to_network_point(problem.start, problem.shape, shape)
    g = to_network_point(problem.goal, problem.shape, shape)
    return NetworkView(free, s, g, k, problem.shape, strict)


class Predictor:
    """CP-RPN weights behind one call: ``predict(problem) -> (H, W) float32 probability``.

    ``weights``: a checkpoint path or the name of a network shipped in the package
    (``cprpn.models.checkpoint.SHIPPED_WEIGHTS``; default: ``DEFAULT_WEIGHTS``). ``backend``,
    ``threads`` (default ``DEFAULT_THREADS``: one thread, see the README's thread table; 0 keeps
    torch's setting) and ``max_bytes`` (memory limit of one forward): see
    :class:`cprpn.models.export.InferenceSession`. ``max_input_side`` overrides the weights' cap.
    """

    def __init__(self, weights: str | Path | None = None, backend: str = "auto",
                 threads: int | None = None, max_bytes: int | str | None = None,
                 max_input_side: int | None = None) -> None:
        from cprpn.models.checkpoint import load_checkpoint, model_from_checkpoint, weights_path
        from cprpn.models.export import InferenceSession

        self.weights = weights_path(weights)
        ckpt = load_checkpoint(self.weights)
        try:
            self.meta = PlanningMeta.from_dict(ckpt.get("planning"))
        except ConfigError as e:
            raise WeightsError(f"checkpoint {self.weights}: {e}") from None
        if max_input_side is not None:
            self.meta = PlanningMeta.from_dict({**self.meta.to_dict(), "max_input_side": max_input_side})
        self.model = model_from_checkpoint(ckpt, self.weights)
        threads = DEFAULT_THREADS if threads is None else (None if threads == 0 else threads)
        self.session = InferenceSession(self.model, backend=backend, threads=threads, max_bytes=max_bytes)

    @property
    def name(self) -> str:
        return self.weights.name

    def view_factor(self, problem: Problem) -> float:
        """Map pixels per view pixel by the weights' view rule (:func:`view_factor`)."""
        m = self.meta
        return view_factor(problem, m.resolution_m, m.max_input_side, m.view_growth, m.max_coarsening)

    def view(self, problem: Problem, factor: float | None = None) -> NetworkView:
        """The network's view of ``problem``: resampled, capped, its longer side snapped down to
        the network's padding multiple when that costs under 5 % of the resolution, and coarsened
        until the memory estimate of one forward fits the session's limit (so large maps plan
        instead of failing). ``factor`` (map pixels per view pixel) replaces :func:`view_factor`'s.
        A bare mask of unknown resolution is taken to be at 0.05 m/px, like a bare image file."""
        from cprpn.models.cprpn import PAD_MULTIPLE
        from cprpn.models.memory import estimate_peak_bytes

        k = factor if factor is not None else self.view_factor(problem)
        shape = network_shape(problem.shape, k)
        side = max(shape)
        snapped = side - side % PAD_MULTIPLE
        if snapped < side and snapped >= (1 - _SNAP_LOSS) * side:
            # the network pads to a multiple of 32: a 257 px side would cost a 288 px forward
            # (25 % more pixels); 256 loses 0.4 % of the resolution
            k = max(problem.shape) / snapped
            shape = network_shape(problem.shape, k)
        while shape[0] > 32 or shape[1] > 32:
            ph, pw = (n + (-n % PAD_MULTIPLE) for n in shape)
            if estimate_peak_bytes(self.model.config, ph, pw) <= self.session.max_bytes:
                break
            k *= _COARSEN
            shape = network_shape(problem.shape, k)
        return view_at(problem, k)

    def encode(self, view: NetworkView) -> np.ndarray:
        """(C, h, w) float32 network input of a view (C = the model's input channels)."""
        return encode_input(view.free, view.start, view.goal, channels=self.model.config.in_chans)

    batcher = None  # a ForwardBatcher once enable_batching is called

    def enable_batching(self, window_s: float, max_batch: int, batcher: Callable | None = None) -> None:
        """Group concurrent forwards of equal-sized views into one batched forward (a service's
        concurrent requests): ``batcher(run, window_s, max_batch)``, by default
        :class:`cprpn.planning.batching.ForwardBatcher` (Ray Serve's own batching in a Ray
        deployment: :class:`cprpn.serve.ray_serve.ServeBatcher`)."""
        from cprpn.planning.batching import ForwardBatcher

        self.batcher = (batcher or ForwardBatcher)(self.session.predict_proba, window_s, max_batch)

    def last_batch(self) -> dict | None:
        """The calling thread's last forward's batch size and wait, when batching is on."""
        return self.batcher.last() if self.batcher is not None else None

    def forward(self, view: NetworkView) -> np.ndarray:
        """Corridor probability (h, w) float32 on ``view``."""
        return self.run(self.encode(view))

    def run(self, x: np.ndarray) -> np.ndarray:
        """Corridor probability (h, w) float32 of an encoded input (:meth:`encode`)."""
        return self.batcher(x) if self.batcher is not None else self.session.predict_proba(x)

    def predict(self, problem: Problem, factor: float | None = None) -> tuple[np.ndarray, NetworkView]:
        """Corridor probability (h, w) float32 on the network's view, and that view."""
        v = self.view(problem, factor)
        return self.forward(v), v
