"""Region rules: how a corridor-probability map becomes the region the planner works in.

One convention everywhere: a pixel is in the region when ``prob >= cutoff`` (and free).

- :class:`FixedThreshold` — one cut-off for every problem. Simple, but a compromise: too wide
  where the network is confident, broken where it is not.
- :class:`ConnectingThreshold` — per problem, the highest cut-off in [lo, hi] whose region still
  joins start and goal (the smallest connected superlevel set), or ``lo`` when none does, which
  leaves the widest region for the ladder's repairs.

A rule travels with the weights as a typed checkpoint field (``{"kind": "fixed", "cutoff": t}`` or
``{"kind": "connecting", "lo": a, "hi": b}``, see :func:`rule_from_dict`), so the bench, the eval
scripts, the demo and the services all apply the rule the weights were tuned with.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cprpn.errors import ConfigError
from cprpn.maps.grid import point_cell
from cprpn.search.connectivity import reachable

THRESHOLD_TOL = 1.0 / 128  # bisection resolution of the connecting threshold
DEFAULT_CUTOFF = 0.5       # the rule of a checkpoint that stores none


def _cutoff(name: str, v, closed: bool = False) -> float:
    """``v`` as a float in (0, 1) (``closed``: [0, 1]), else ConfigError naming ``name``."""
    span = "[0, 1]" if closed else "(0, 1)"
    try:
        t = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number in {span}, got {v!r}") from None
    inside = 0.0 <= t <= 1.0 if closed else 0.0 < t < 1.0
    if isinstance(v, bool) or not math.isfinite(t) or not inside:
        raise ConfigError(f"{name} must be a number in {span}, got {v!r}")
    return t


THRESHOLD_RANGE_TEXT = "[0, 1]"  # what help texts and errors say a fixed threshold may be


def check_threshold(value, name: str = "threshold") -> float:
    """A fixed corridor cut-off in [0, 1] (0 keeps all free space), else ConfigError naming
    ``name``. The one check behind ``--threshold``, the ROS ``threshold`` parameter and HTTP."""
    return _cutoff(name, value, closed=True)


def check_threshold_range(value, name: str = "threshold range") -> tuple[float, float]:
    """(lo, hi) of a connecting threshold, 0 < lo <= hi < 1, else ConfigError naming ``name``."""
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be two numbers (lo, hi), got {value!r}") from None
    lo, hi = _cutoff(f"{name} low", lo), _cutoff(f"{name} high", hi)
    if lo > hi:
        raise ConfigError(f"{name} needs lo <= hi, got ({lo:g}, {hi:g})")
    return lo, hi


@dataclass(frozen=True)
class FixedThreshold:
    """Region = {prob >= cutoff}; 0 keeps all free space, 1 only certain pixels."""

    cutoff: float = DEFAULT_CUTOFF

    def __post_init__(self) -> None:
        object.__setattr__(self, "cutoff", check_threshold(self.cutoff))

    def choose(self, free: np.ndarray, prob: np.ndarray, start, goal,
               strict: np.ndarray | None = None) -> float:
        return self.cutoff

    def to_dict(self) -> dict:
        return {"kind": "fixed", "cutoff": self.cutoff}

    def describe(self) -> str:
        return f"fixed threshold {self.cutoff:g}"


@dataclass(frozen=True)
class ConnectingThreshold:
    """Region = {prob >= t}, t the highest cut-off in [lo, hi] that joins start and goal."""

    lo: float
    hi: float

    def __post_init__(self) -> None:
        lo, hi = check_threshold_range((self.lo, self.hi))
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def choose(self, free: np.ndarray, prob: np.ndarray, start, goal,
               strict: np.ndarray | None = None) -> float:
        """The cut-off; with ``strict`` (the view where a pixel is free only when the whole map
        under it is) connectivity is judged there first: a region joined in the strict view is
        joined at map resolution, where a wall thinner than the view's factor still stands."""
        if strict is not None:
            t = connecting_threshold(strict, prob, start, goal, self.lo, self.hi)
            if t is not None:
                return t
        t = connecting_threshold(free, prob, start, goal, self.lo, self.hi)
        return self.lo if t is None else t

    def to_dict(self) -> dict:
        return {"kind": "connecting", "lo": self.lo, "hi": self.hi}

    def describe(self) -> str:
        return f"connecting threshold in [{self.lo:g}, {self.hi:g}]"


RegionRule = FixedThreshold | ConnectingThreshold


def apply_rule(rule: RegionRule, free: np.ndarray, prob: np.ndarray, start, goal,
               strict: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """(region mask, cut-off used): ``prob >= cutoff`` for the cut-off the rule picks."""
    t = rule.choose(free, prob, start, goal, strict)
    return prob >= t, t


def rule_from_dict(d: dict | None) -> RegionRule:
    """Parse the checkpoint field; None gives the default fixed threshold."""
    if d is None:
        return FixedThreshold()
    if not isinstance(d, dict):
        raise ConfigError(f"region rule must be a dict, got {d!r}")
    kind = d.get("kind")
    keys = {"fixed": {"kind", "cutoff"}, "connecting": {"kind", "lo", "hi"}}
    if kind not in keys:
        raise ConfigError(f"unknown region rule kind {kind!r}; expected 'fixed' or 'connecting'")
    if set(d) != keys[kind]:
        raise ConfigError(f"region rule {kind!r} needs exactly the keys {sorted(keys[kind])}, got {sorted(d)}")
    return FixedThreshold(d["cutoff"]) if kind == "fixed" else ConnectingThreshold(d["lo"], d["hi"])


def rule_from_options(threshold: float | None = None,
                      threshold_range: tuple[float, float] | None = None) -> RegionRule | None:
    """The rule a user asked for (``--threshold T`` or ``--threshold-range LO HI``), None if neither."""
    if threshold is not None and threshold_range is not None:
        raise ConfigError("give either a fixed threshold or a threshold range, not both")
    if threshold is not None:
        return FixedThreshold(threshold)
    if threshold_range is not None:
        return ConnectingThreshold(*check_threshold_range(threshold_range))
    return None


def connecting_threshold(free: np.ndarray, prob: np.ndarray, start, goal, lo: float,
                         hi: float) -> float | None:
    """Highest cut-off t in [lo, hi] (to 1/128) with start and goal joined in {prob >= t} ∩ free.

    Why: the largest connecting t gives the smallest region that still holds a path; bisection is
    exact because raising t only removes pixels. The start and goal pixels count as inside (the
    region planner hooks them up anyway). None when even ``lo`` does not connect.
    """
    free = np.asarray(free, dtype=bool)
    s, g = point_cell(start), point_cell(goal)
    centres = (float(s[1]), float(s[0])), (float(g[1]), float(g[0]))  # (x, y) of those pixels

    def joins(t: float) -> bool:
        m = (prob >= t) & free
        m[s] = m[g] = True
        return reachable(m, *centres)

    if joins(hi):
        return float(hi)
    if not joins(lo):
        return None
    while hi - lo > THRESHOLD_TOL:  # invariant: lo joins, hi does not
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if joins(mid) else (lo, mid)
    return float(lo)
