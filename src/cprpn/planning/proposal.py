"""What a region proposer returns: one :class:`Proposal` type for CP-RPN and the learned baselines.

A proposal is a region on the map's pixels (the corridor a planner works in, or the mask it is
restricted to) plus, when a network made it, the probability on the network's view and how long
it took. The HTTP viewer, the RViz corridor, ``plan --png`` and the bench all read this one type
(``PlanResult.proposal``), so no caller needs to know which proposer ran.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

_SAFETY = 1.25       # a cost estimate is multiplied by this before it is trusted
PROPOSAL_SHARE = 0.5  # a proposal may take this share of the time left; the rest is for planning

if TYPE_CHECKING:  # the view type lives with the predictor; no import cycle at run time
    from cprpn.planning.predictor import NetworkView


@dataclass
class Proposal:
    """A proposed region and what it was made from.

    ``region``: (H, W) bool on the map. ``prob``: (h, w) float32 on the network's view (None
    when the proposer has no probability). ``view``: the network's view (None: the map itself).
    ``cutoff``: the threshold the region rule chose (None when not a threshold rule).
    ``timings``: stage -> seconds ("inference": view + forward, "threshold": rule + mapping back;
    CP-RPN's proposer also splits "inference" into "view", "hint" and "forward").
    ``info``: scalars for reports (weights, view size, factor, mask statistics).
    """

    region: np.ndarray
    prob: np.ndarray | None = None
    view: NetworkView | None = None
    cutoff: float | None = None
    timings: dict[str, float] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def inference_s(self) -> float:
        return float(self.timings.get("inference", 0.0))

    @property
    def rule_s(self) -> float:
        return float(self.timings.get("threshold", 0.0))

    @property
    def pixels(self) -> int:
        """Pixels of the region (the one region size reported everywhere is region ∩ free:
        ``PlanResult.region_px``; this is the raw proposal)."""
        return int(np.count_nonzero(self.region))

    def prob_on_map(self) -> np.ndarray | None:
        """(H, W) float32 probability on the map's pixels (bilinear; for pictures), or None."""
        if self.prob is None:
            return None
        if self.view is None or tuple(self.prob.shape) == tuple(self.region.shape):
            return np.asarray(self.prob, dtype=np.float32)
        from cprpn.data.rescale import upsample_prob
        return upsample_prob(self.prob, self.view.map_shape)


class ProposalCost:
    """Seconds a proposal costs: ``scale`` x (``fixed`` + ``per_view_px`` x padded view pixels +
    ``per_map_px`` x map pixels), the fixed part being the network's per-forward overhead (the
    hint's distance fields, layer launches), the view part the forward itself and the map part
    the view's area pass and the region's mapping back.

    Why a model and not a guess: the forward cannot be interrupted, so whether it fits must be
    known before it starts. The shape comes from CP-RPN's shipped weights on this project's 2-core
    VM (one torch thread; a 480² map seen at 120²: 44 ms, 3840² at 320²: 151 ms, measured with
    other jobs on the machine); ``scale`` follows the machine it runs on: each proposal moves it
    towards observed / modelled (an exponential average; a warm-up spike counts at most 3x), under
    a lock, since services share one planner across threads.
    """

    def __init__(self, fixed: float = 0.025, per_view_px: float = 1.1e-6, per_map_px: float = 1.2e-9) -> None:
        self.fixed, self.per_view_px, self.per_map_px = fixed, per_view_px, per_map_px
        self.scale = 1.0
        self._lock = threading.Lock()

    def model(self, map_px: int, view_px: int) -> float:
        return self.fixed + self.per_view_px * view_px + self.per_map_px * map_px

    def estimate(self, map_px: int, view_px: int) -> float:
        """Seconds to budget for a proposal (the model x ``scale`` x a safety margin)."""
        return _SAFETY * self.scale * self.model(map_px, view_px)

    def observe(self, map_px: int, view_px: int, seconds: float, alpha: float = 0.3) -> None:
        """Update ``scale`` from one proposal that took ``seconds``."""
        ratio = seconds / self.model(map_px, view_px)
        with self._lock:
            self.scale += alpha * (min(ratio, 3.0 * self.scale) - self.scale)
