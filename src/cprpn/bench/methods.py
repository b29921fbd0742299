"""Benchmark methods as plug-ins: a name -> how to build the planner and which region it gets.

A method is a :class:`MethodSpec`: the planner's registry name and constructor arguments, the
region it receives (none, the ground-truth corridor, or the CP-RPN prediction), its stop
condition (the time limit, or MPT's target protocol) and whether it takes network options. The
harness never special-cases a method; a new baseline (U-Net, MPT, MPNet) joins with one
:func:`register_method` call::

    register_method(MethodSpec("mpt-rrtstar", planner="mpt-rrtstar", kind="learned", stop="target",
                               network=True, paper_row="MPT-RRT*"))

Timing protocol (DESIGN §6): ``e2e_s`` is the wall time from the problem to the path, including
network inference (the learned planners' proposals); ``planner_s`` is that minus the
inference. The ground-truth corridor of the oracle methods is given for free (it is the answer
key) and is not timed; its construction time is recorded as ``region_s`` beside.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from cprpn.errors import ConfigError, CprpnError, InvalidPointError

REGION_KINDS = ("none", "oracle")
STOP_KINDS = ("limit", "target")


@dataclass(frozen=True)
class MethodSpec:
    """How to build and call one benchmarked method."""

    name: str
    planner: str                      # name in cprpn.planning.registry
    kwargs: dict = field(default_factory=dict)
    region: str = "none"              # "none" | "oracle" (GT corridor, given in the planner's role)
    kind: str = "exact"               # "exact" | "sampling" | "region" | "learned" (for the report)
    stop: str = "limit"               # "limit": stop at --time-limit; "target": MPT's protocol,
                                      # cost <= (1 + delta) x the any-angle reference or the limit
    network: bool = False             # takes --weights/--backend and the per-worker threads
    net_options: tuple[str, ...] = ("weights", "backend", "threads")  # which of those it takes
                                      # (the learned baselines load their own weights, so they
                                      # take only the threads; CP-RPN's --weights are not theirs)
    warmup: str = "first"             # "first": warm up on a worker's first problem; "shape":
                                      # also on the first problem of every new map shape (a
                                      # network backend may compile per input shape)
    warmup_runs: int = 1              # least untimed solves per warm-up (torch needs a few)
    paper_row: str | None = None      # the Table I row this method reproduces
    quick: bool = False               # part of --quick's default method set
    description: str = ""
    suites: tuple[str, ...] | None = None  # run only on these suites (None = all)

    def __post_init__(self) -> None:
        if self.warmup not in ("first", "shape"):
            raise ConfigError(f"method {self.name!r}: warmup must be 'first' or 'shape', got {self.warmup!r}")
        if self.region not in REGION_KINDS:
            raise ConfigError(f"method {self.name!r}: region must be one of {REGION_KINDS}, got {self.region!r}")
        if self.stop not in STOP_KINDS:
            raise ConfigError(f"method {self.name!r}: stop must be one of {STOP_KINDS}, got {self.stop!r}")

    @property
    def uses_region(self) -> bool:
        """Whether the method plans inside a region (so rung 0 = "in-region success" applies)."""
        return self.region != "none" or self.kind == "learned"


_RRT = {"stop": "target", "kind": "sampling"}  # MPT's protocol: stop at the reference (+5 %) or the limit
_NET = {"network": True, "warmup": "shape", "warmup_runs": 3}
_NET_KEYS = ("weights", "backend", "threads")  # constructor options of the learned planner
_BASELINE = {**_NET, "net_options": ("threads",)}

METHODS: dict[str, MethodSpec] = {}


def register_method(spec: MethodSpec, replace_existing: bool = False) -> MethodSpec:
    """Add a method to the registry (the CLI's --methods choices come from here)."""
    if spec.name in METHODS and not replace_existing:
        raise ConfigError(f"method {spec.name!r} is already registered")
    METHODS[spec.name] = spec
    return spec


for _spec in (
    MethodSpec("cprpn", "cprpn", kind="learned", paper_row="CP-RPN + Voronoi", quick=True,
               description="CP-RPN region + skeleton planner with fallback ladder", **_NET),
    MethodSpec("region-oracle", "region", region="oracle", kind="region", quick=True,
               description="region planner on the ground-truth corridor (upper bound for CP-RPN)"),
    MethodSpec("astar", "astar", quick=True, description="8-connected A* on the full map"),
    MethodSpec("anyangle", "anyangle", quick=True, description="any-angle (Theta*) on the full map"),
    MethodSpec("rrtstar", "rrtstar", paper_row="RRT*", quick=True,
               description="OMPL RRT*, full map, stops at 1.05 x the reference length", **_RRT),
    MethodSpec("informed-rrtstar", "informed-rrtstar", paper_row="IRRT*", quick=True,
               description="OMPL Informed RRT*, full map, same stopping rule", **_RRT),
    MethodSpec("rrtstar-masked", "rrtstar-masked", region="oracle", quick=True,
               description="RRT* inside the ground-truth corridor (oracle region)", **_RRT),
    MethodSpec("cprpn-rrtstar", "cprpn-rrtstar", stop="target", kind="learned",
               description="RRT* inside the CP-RPN predicted region (MPT-RRT*'s protocol)", **_NET),
    # the learned baselines (cprpn.baselines; weights in weights/baselines/, trained with
    # `cprpn train-baseline`): MPT's protocol, their own mask, no CP-RPN weights
    MethodSpec("unet-rrtstar", "unet-rrtstar", paper_row="UNet-RRT*", kind="learned", stop="target",
               description="U-Net patch mask + RRT* inside it (MPT code base)", **_BASELINE),
    MethodSpec("mpt-rrtstar", "mpt-rrtstar", paper_row="MPT-RRT*", kind="learned", stop="target",
               description="Motion Planning Transformer mask + RRT* inside it", **_BASELINE),
    MethodSpec("mpt-irrtstar", "mpt-irrtstar", paper_row="MPT-IRRT*", kind="learned", stop="target",
               description="MPT mask + Informed RRT* inside it", **_BASELINE),
    MethodSpec("mpt-rrtstar-ee", "mpt-rrtstar-ee", paper_row="MPT-RRT*-EE", kind="learned",
               stop="target", description="MPT mask for 1 s, then the full map (same tree)",
               **_BASELINE),
    MethodSpec("mpnet", "mpnet", paper_row="MPNet", kind="learned",
               description="MPNet: neural planning + replanning + classical fallback", **_BASELINE),
    MethodSpec("mpnet-neural", "mpnet-neural", kind="learned",
               description="MPNet without the classical fallback (neural success only)",
               **_BASELINE),
):
    register_method(_spec)


def method_names() -> list[str]:
    return list(METHODS)


def quick_method_names() -> list[str]:
    return [n for n, s in METHODS.items() if s.quick]


def get_method(name: str) -> MethodSpec:
    if name not in METHODS:
        raise ConfigError(f"unknown method {name!r}; choose from: {', '.join(METHODS)}")
    return METHODS[name]


def ablation_method(name: str, checkpoint: str, base: str = "cprpn") -> MethodSpec:
    """The CP-RPN planner with another checkpoint, for Table II (``--ablation NAME=CKPT``)."""
    base = get_method(base)
    return replace(base, name=f"ablation:{name}", kwargs={**base.kwargs, "weights": str(checkpoint)},
                   paper_row=None, quick=False, suites=None,
                   description=f"CP-RPN ablation {name} ({checkpoint})")


class MethodUnavailable(CprpnError):
    """A method cannot be built here (module not written yet, no weights, ...)."""


@dataclass
class Attempt:
    """One timed run of a method on one problem."""

    result: object          # PlanResult
    e2e_s: float            # wall time, problem -> path (inference included)
    inference_s: float      # network time inside e2e (0 for classical planners)
    region_s: float | None  # untimed oracle corridor construction (None when no oracle)
    region: np.ndarray | None  # the region the planner was given (None for "none")
    proposed: np.ndarray | None = None  # the region a learned planner proposed (for figures)


class BuiltMethod:
    """A method's planner, built once per worker (the model is loaded in the constructor)."""

    def __init__(self, spec: MethodSpec, *, time_limit_s: float | None = None,
                 weights: str | None = None, backend: str | None = None,
                 threads: int | None = None, halfwidth_px: float | None = None) -> None:
        from cprpn.planning.registry import get_planner

        self.spec = spec
        self.time_limit_s = time_limit_s
        self.halfwidth_px = halfwidth_px
        self.warmed_shapes: set[tuple[int, int]] = set()
        net = {k: v for k, v in zip(_NET_KEYS, (weights, backend, threads))
               if v is not None and k in spec.net_options} if spec.network else {}
        try:
            self.planner = get_planner(spec.planner, **{**spec.kwargs, **net})
        except ModuleNotFoundError as e:
            raise MethodUnavailable(f"planner module {e.name!r} is not available") from e
        except (ImportError, OSError, CprpnError) as e:
            raise MethodUnavailable(f"{type(e).__name__}: {e}") from e

    def stop_for(self, problem):
        """The stop condition of this method on ``problem`` (see MethodSpec.stop)."""
        from cprpn.planning.stop import protocol, time_limit

        if self.spec.stop == "target" and problem.ref_length is not None:
            return protocol("target", time_limit_s=self.time_limit_s, reference_length=problem.ref_length)
        return time_limit(self.time_limit_s) if self.time_limit_s is not None else None

    def region_for(self, free: np.ndarray, problem) -> tuple[np.ndarray | None, float | None]:
        """The untimed oracle corridor (ground truth) when the method wants one."""
        if self.spec.region != "oracle":
            return None, None
        if problem.ref_path is None:  # no path exists, so the ground-truth corridor is empty
            return np.zeros(free.shape, dtype=bool), 0.0
        from cprpn.data.encoding import corridor_mask

        kw = {} if self.halfwidth_px is None else {"halfwidth_px": self.halfwidth_px}
        t0 = time.perf_counter()
        region = corridor_mask(free, np.asarray(problem.ref_path), **kw)
        return region, time.perf_counter() - t0

    def display_region(self, free: np.ndarray, problem, attempt: Attempt) -> np.ndarray | None:
        """The region to draw in the examples figure: the one given, or the one the planner
        proposed (``PlanResult.proposal``)."""
        return attempt.region

    def run(self, free: np.ndarray, problem) -> Attempt:
        """Solve one problem and time it (see the module docstring for what is timed)."""
        from cprpn.bench.suites import problem_resolution
        from cprpn.planning.base import INVALID, PlanResult
        from cprpn.planning.problem import Problem

        region, region_s = self.region_for(free, problem)
        stop = self.stop_for(problem)
        t0 = time.perf_counter()
        try:
            query = self.planner.given(Problem(free, problem.start, problem.goal,
                                               resolution=problem_resolution(problem)), region)
        except InvalidPointError as e:
            result = PlanResult(INVALID, planner=self.planner.name, info={"reason": str(e)})
            return Attempt(result, time.perf_counter() - t0, 0.0, region_s, region)
        result = self.planner.solve(query, stop)
        e2e = time.perf_counter() - t0
        inference = float(result.timings.get("inference", 0.0))
        proposed = None if result.proposal is None else result.proposal.region
        result.proposal = None  # the region is kept in the Attempt; the rest is not needed
        if region is None and proposed is not None and result.rung is None \
                and result.info.get("explored_after_s") is None:
            region = proposed  # a planner restricted to its own proposal: in-region = solved in it
        return Attempt(result, e2e, inference, region_s, region, proposed)
