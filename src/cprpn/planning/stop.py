"""Stop conditions: when a planner must return (OMPL's PlannerTerminationCondition, in Python).

Why a separate object: a time budget, "stop at the first solution", "stop once the path is short
enough" (MPT's protocol: cost <= (1 + delta) x reference) and an iteration cap are properties of a
*query*, not of a planner. Passing them to ``solve`` lets one planner instance serve every
protocol, and lets the bench, the CLI and the services ask every planner the same thing.

A condition is called with the planner's :class:`Progress` and returns True when the planner
should stop. Conditions combine with ``|`` (stop when either says so) and ``&`` (when both do)::

    stop = cost_below(1.05 * ref) | time_limit(5.0)     # MPT's "target" protocol
    stop = first_solution() | time_limit(10.0)          # "first"
    stop = time_limit(1.0)                              # "budget": improve for one second

Every planner honours the time limit; a planner that has no solution when it is told to stop
returns TIMEOUT. Exact planners have no anytime improvement, so for them only the time limit and
the iteration cap matter (they return their optimum as soon as they have it).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from cprpn.errors import ConfigError

PROTOCOLS = ("first", "target", "budget")
DEFAULT_TIME_LIMIT_S = 10.0  # cap of the "first" and "target" protocols
DEFAULT_BUDGET_S = 1.0       # "budget": OMPL's own default solve time (SimpleSetup::solve(1.0))
DEFAULT_DELTA = 0.05         # "target": stop at (1 + delta) x the reference length (MPT)


@dataclass
class Progress:
    """What a planner reports to its stop condition.

    ``started`` is a ``time.perf_counter()`` value; ``best_cost`` is the length in pixels of the
    best solution so far (inf when there is none); ``iterations`` counts the planner's own unit
    of work (sampling iterations, expansion chunks).
    """

    started: float = field(default_factory=time.perf_counter)
    iterations: int = 0
    best_cost: float = math.inf

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self.started

    @property
    def solved(self) -> bool:
        return math.isfinite(self.best_cost)


class StopCondition:
    """Base class: ``cond(progress) -> bool``; combine with ``|`` and ``&``."""

    def __call__(self, progress: Progress) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    def __or__(self, other: StopCondition) -> StopCondition:
        return AnyOf(self, _check(other))

    def __and__(self, other: StopCondition) -> StopCondition:
        return AllOf(self, _check(other))

    # what planners may read to configure themselves (OMPL's cost threshold, a clock)
    def time_limit_s(self) -> float | None:
        """The time after which this condition is certainly true (None: no such bound)."""
        return None

    def cost_target(self) -> float | None:
        """The largest cost that satisfies a cost condition reachable by an OR path (None: none)."""
        return None

    def wants_first(self) -> bool:
        """True when the first solution alone satisfies this condition."""
        return False


@dataclass(frozen=True)
class TimeLimit(StopCondition):
    seconds: float

    def __call__(self, progress: Progress) -> bool:
        return progress.elapsed_s >= self.seconds

    def time_limit_s(self) -> float | None:
        return self.seconds


@dataclass(frozen=True)
class FirstSolution(StopCondition):
    def __call__(self, progress: Progress) -> bool:
        return progress.solved

    def wants_first(self) -> bool:
        return True


@dataclass(frozen=True)
class CostBelow(StopCondition):
    cost: float

    def __call__(self, progress: Progress) -> bool:
        return progress.best_cost <= self.cost

    def cost_target(self) -> float | None:
        return self.cost


@dataclass(frozen=True)
class Iterations(StopCondition):
    n: int

    def __call__(self, progress: Progress) -> bool:
        return progress.iterations >= self.n


@dataclass(frozen=True)
class AnyOf(StopCondition):
    a: StopCondition
    b: StopCondition

    def __call__(self, progress: Progress) -> bool:
        return self.a(progress) or self.b(progress)

    def time_limit_s(self) -> float | None:
        ts = [t for t in (self.a.time_limit_s(), self.b.time_limit_s()) if t is not None]
        return min(ts) if ts else None

    def cost_target(self) -> float | None:
        cs = [c for c in (self.a.cost_target(), self.b.cost_target()) if c is not None]
        return max(cs) if cs else None

    def wants_first(self) -> bool:
        return self.a.wants_first() or self.b.wants_first()


@dataclass(frozen=True)
class AllOf(StopCondition):
    a: StopCondition
    b: StopCondition

    def __call__(self, progress: Progress) -> bool:
        return self.a(progress) and self.b(progress)

    def time_limit_s(self) -> float | None:
        ta, tb = self.a.time_limit_s(), self.b.time_limit_s()
        return None if ta is None or tb is None else max(ta, tb)

    def cost_target(self) -> float | None:
        ca, cb = self.a.cost_target(), self.b.cost_target()
        cs = [c for c in (ca, cb) if c is not None]
        return min(cs) if cs else None

    def wants_first(self) -> bool:
        return self.a.wants_first() and self.b.wants_first()


def _number(name: str, value, positive: bool) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(v) or (v <= 0 if positive else v < 0):
        raise ConfigError(f"{name} must be a {'positive' if positive else 'non-negative'} finite number, got {value!r}")
    return v


def _check(cond) -> StopCondition:
    if not isinstance(cond, StopCondition):
        raise ConfigError(f"expected a StopCondition, got {cond!r}")
    return cond


def time_limit(seconds: float) -> StopCondition:
    """Stop after ``seconds`` of wall time (measured from the start of ``solve``)."""
    return TimeLimit(_number("time limit", seconds, positive=True))


def first_solution() -> StopCondition:
    """Stop as soon as any solution exists."""
    return FirstSolution()


def cost_below(cost: float) -> StopCondition:
    """Stop once the best path is at most ``cost`` pixels long."""
    return CostBelow(_number("cost threshold", cost, positive=False))


def iterations(n: int) -> StopCondition:
    """Stop after ``n`` iterations of the planner's own loop."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"iteration cap must be a positive integer, got {n!r}")
    return Iterations(n)


def protocol(name: str, *, time_limit_s: float | None = None, budget_s: float | None = None,
             reference_length: float | None = None, delta: float | None = None) -> StopCondition:
    """The three benchmark protocols of the sampling baselines as stop conditions.

    "first": the first solution, at most ``time_limit_s``; "target": until the path is within
    (1 + ``delta``) of ``reference_length`` (MPT), at most ``time_limit_s``; "budget": improve for
    ``budget_s``. Unset values take this module's defaults.
    """
    if name not in PROTOCOLS:
        raise ConfigError(f"unknown protocol {name!r}; choose one of: {', '.join(PROTOCOLS)}")
    limit = time_limit(DEFAULT_TIME_LIMIT_S if time_limit_s is None else time_limit_s)
    if name == "first":
        return first_solution() | limit
    if name == "budget":
        return time_limit(DEFAULT_BUDGET_S if budget_s is None else budget_s)
    if reference_length is None:
        raise ConfigError("the 'target' protocol needs a reference length")
    d = _number("delta", DEFAULT_DELTA if delta is None else delta, positive=False)
    return cost_below((1.0 + d) * _number("reference length", reference_length, positive=False)) | limit


def never() -> StopCondition:
    """A condition that never fires (planners then run to completion)."""
    return _Never()


@dataclass(frozen=True)
class _Never(StopCondition):
    def __call__(self, progress: Progress) -> bool:
        return False
