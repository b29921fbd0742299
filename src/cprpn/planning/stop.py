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

A deadline, not a budget per stage: ``PlannerBase.solve`` starts the clock once
(:func:`start_clock`, OMPL's timed termination condition) and every stage and inner planner gets
that same :class:`Clocked` condition, so a composed planner (network + region planner + ladder)
returns within one limit. The clocked condition carries a :class:`Deadline`: the absolute time
and a one-byte flag that a watchdog thread sets when it passes, which the numba kernels that scale
with the map poll (they run without the GIL), so even one long flood or thinning pass stops on
time; Python stages raise :class:`DeadlineExceeded`, which ``solve`` turns into TIMEOUT.
"""
from __future__ import annotations

import heapq
import itertools
import math
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np

from cprpn.errors import ConfigError
from cprpn.search.cancel import NO_FLAG, Interrupted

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

    @property
    def deadline(self) -> Deadline | None:
        """The absolute deadline once the clock runs (:func:`start_clock`), else None."""
        return None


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


# --------------------------------------------------------------------------- deadlines
class DeadlineExceeded(Interrupted):
    """Raised inside a planner when its deadline passed mid-stage; ``solve`` returns TIMEOUT.
    A cancelled kernel's :class:`~cprpn.search.cancel.Interrupted` is caught the same way."""


class Deadline:
    """An absolute ``time.perf_counter()`` time and the flag a watchdog sets when it passes.

    ``flag`` is a 1-byte array that numba kernels poll every few thousand steps; they run with
    ``nogil=True`` so the watchdog thread can set it while they work. ``at`` is inf for a
    condition without a time limit (the flag is then never set).
    """

    __slots__ = ("at", "flag")

    def __init__(self, at: float) -> None:
        self.at = float(at)
        if math.isfinite(self.at):
            self.flag = np.zeros(1, np.uint8)
            _WATCHDOG.arm(self.at, self.flag)
        else:
            self.flag = NO_FLAG

    def remaining_s(self) -> float:
        """Seconds left (0 when passed; inf without a limit)."""
        return max(0.0, self.at - time.perf_counter())

    def expired(self) -> bool:
        if time.perf_counter() >= self.at:
            self.flag[0] = 1
            return True
        return bool(self.flag[0])

    def check(self, stage: str = "") -> None:
        """Raise :class:`DeadlineExceeded` naming ``stage`` when the deadline has passed."""
        if self.expired():
            raise DeadlineExceeded(stage)

    def kernel_done(self, stage: str) -> None:
        """After a polling kernel returned early: raise when it was the flag that stopped it."""
        if self.flag[0]:
            raise DeadlineExceeded(stage)


class _Watchdog:
    """One daemon thread for the process: sets each armed flag when its time comes."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, np.ndarray]] = []
        self._count = itertools.count()
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None

    def arm(self, at: float, flag: np.ndarray) -> None:
        with self._cv:
            heapq.heappush(self._heap, (at, next(self._count), flag))
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._run, name="cprpn-deadline", daemon=True)
                self._thread.start()
            self._cv.notify()

    def _run(self) -> None:
        with self._cv:
            while True:
                now = time.perf_counter()
                while self._heap and self._heap[0][0] <= now:
                    heapq.heappop(self._heap)[2][0] = 1
                self._cv.wait(None if not self._heap else self._heap[0][0] - now)


_WATCHDOG = _Watchdog()


@dataclass(frozen=True)
class Clocked(StopCondition):
    """A stop condition whose clock started at ``started``: every time limit inside it counts
    from there, whoever evaluates it (an inner planner, a later stage). Made by :func:`start_clock`."""

    cond: StopCondition
    started: float
    clock: Deadline

    def __call__(self, progress: Progress) -> bool:
        if self.clock.expired():
            return True
        return self.cond(replace(progress, started=self.started)) if progress.started != self.started \
            else self.cond(progress)

    def time_limit_s(self) -> float | None:
        return self.cond.time_limit_s()

    def cost_target(self) -> float | None:
        return self.cond.cost_target()

    def wants_first(self) -> bool:
        return self.cond.wants_first()

    @property
    def deadline(self) -> Deadline:
        return self.clock


def start_clock(stop: StopCondition | None, now: float | None = None) -> Clocked | None:
    """``stop`` with its clock started now (or at ``now``); a condition already running is
    returned as it is, so inner planners share the outer deadline. None stays None."""
    if stop is None or isinstance(stop, Clocked):
        return stop
    started = time.perf_counter() if now is None else float(now)
    limit = stop.time_limit_s()
    return Clocked(_check(stop), started, Deadline(started + limit if limit is not None else math.inf))


def deadline_of(stop: StopCondition | None) -> Deadline | None:
    """The running deadline of a clocked condition (None when there is none or no limit)."""
    d = stop.deadline if stop is not None else None
    return d if d is not None and math.isfinite(d.at) else None


def remaining_s(stop: StopCondition | None) -> float:
    """Seconds left before ``stop``'s deadline (inf when it has none)."""
    d = deadline_of(stop)
    return math.inf if d is None else d.remaining_s()


def kernel_flag(stop: StopCondition | None) -> np.ndarray:
    """The flag a polling numba kernel should watch for ``stop`` (NO_FLAG without a deadline)."""
    d = deadline_of(stop)
    return NO_FLAG if d is None else d.flag
