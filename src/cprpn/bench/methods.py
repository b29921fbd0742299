"""Benchmark methods as plug-ins: a name -> how to build the planner and which region it gets.

A method is a :class:`MethodSpec`: the planner's registry name and constructor arguments, the
region it receives (none, the ground-truth corridor, or the CP-RPN prediction) and which bench
options it takes (time limit, reference length, weights). The harness never special-cases a
method; a new baseline (U-Net, MPT, MPNet) joins with one :func:`register_method` call::

    register_method(MethodSpec("mpt-rrtstar", planner="mpt-rrtstar", kind="learned",
                               weights_kw="weights", paper_row="MPT-RRT*"))

Timing protocol (DESIGN §6): ``e2e_s`` is the wall time from the problem to the path, including
network inference and, for "cprpn" regions, the prediction; ``planner_s`` is that minus the
inference. The ground-truth corridor of the oracle methods is given for free (it is the answer
key) and is not timed; its construction time is recorded as ``region_s`` beside.
"""
from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field, replace

import numpy as np

from cprpn.errors import ConfigError, CprpnError

REGION_KINDS = ("none", "oracle", "cprpn")


@dataclass(frozen=True)
class MethodSpec:
    """How to build and call one benchmarked method."""

    name: str
    planner: str                      # name in cprpn.planning.registry
    kwargs: dict = field(default_factory=dict)
    region: str = "none"              # "none" | "oracle" (GT corridor) | "cprpn" (predicted)
    kind: str = "exact"               # "exact" | "sampling" | "region" | "learned" (for the report)
    time_limit_kw: str | None = None  # constructor keyword that receives --time-limit
    reference_kw: str | None = None   # plan() keyword that receives the any-angle reference length
    weights_kw: str | None = None     # constructor keyword that receives --weights
    backend_kw: str | None = None     # constructor keyword that receives --backend (inference)
    threads_kw: str | None = None     # constructor keyword that receives the per-worker threads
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

    @property
    def uses_region(self) -> bool:
        """Whether the method plans inside a region (so rung 0 = "in-region success" applies)."""
        return self.region != "none" or self.kind == "learned"


_RRT = {"protocol": "target"}  # MPT's protocol: stop at the reference length (+5 %) or the limit
_NET = {"weights_kw": "weights", "backend_kw": "backend", "threads_kw": "threads", "warmup": "shape",
        "warmup_runs": 3}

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
    MethodSpec("rrtstar", "rrtstar", dict(_RRT), kind="sampling", time_limit_kw="time_limit_s",
               reference_kw="reference_length", paper_row="RRT*", quick=True,
               description="OMPL RRT*, full map, stops at 1.05 x the reference length"),
    MethodSpec("informed-rrtstar", "informed-rrtstar", dict(_RRT), kind="sampling",
               time_limit_kw="time_limit_s", reference_kw="reference_length", paper_row="IRRT*",
               quick=True, description="OMPL Informed RRT*, full map, same stopping rule"),
    MethodSpec("rrtstar-masked", "rrtstar-masked", dict(_RRT), region="oracle", kind="sampling",
               time_limit_kw="time_limit_s", reference_kw="reference_length", quick=True,
               description="RRT* inside the ground-truth corridor (oracle region)"),
    MethodSpec("cprpn-rrtstar", "rrtstar-masked", dict(_RRT), region="cprpn", kind="learned",
               time_limit_kw="time_limit_s", reference_kw="reference_length",
               description="RRT* inside the CP-RPN predicted region (MPT-RRT*'s protocol)", **_NET),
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
                   weights_kw=None, paper_row=None, quick=False, suites=None,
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


class BuiltMethod:
    """A method's planner, built once per worker (the model is loaded in the constructor)."""

    def __init__(self, spec: MethodSpec, *, time_limit_s: float | None = None,
                 weights: str | None = None, backend: str | None = None,
                 threads: int | None = None, halfwidth_px: float = 10.0) -> None:
        from cprpn.planning.registry import get_planner

        self.spec = spec
        self.halfwidth_px = float(halfwidth_px)
        self.warmed_shapes: set[tuple[int, int]] = set()
        kw = dict(spec.kwargs)
        net = {}  # options of the network part
        for key, val in ((spec.weights_kw, weights), (spec.backend_kw, backend),
                         (spec.threads_kw, threads)):
            if key and val is not None:
                net[key] = val
        if spec.time_limit_kw and time_limit_s is not None:
            kw[spec.time_limit_kw] = float(time_limit_s)
        try:
            if spec.region == "cprpn":
                # the predictor is the learned planner itself (propose() + its region rule); the
                # network options go to it, the rest to the masked planner
                self.predictor = get_planner("cprpn", **{**{k: v for k, v in kw.items()
                                                            if k in ("weights", "backend", "threads")},
                                                         **net})
                kw = {k: v for k, v in kw.items() if k not in ("weights", "backend", "threads")}
                self.planner = get_planner(spec.planner, **kw)
            else:
                self.predictor = None
                self.planner = get_planner(spec.planner, **{**kw, **net})
        except ModuleNotFoundError as e:
            raise MethodUnavailable(f"planner module {e.name!r} is not available") from e
        except (ImportError, OSError, CprpnError) as e:
            raise MethodUnavailable(f"{type(e).__name__}: {e}") from e
        self._plan_takes_reference = bool(spec.reference_kw) and \
            spec.reference_kw in inspect.signature(self.planner.plan).parameters

    def region_for(self, free: np.ndarray, problem) -> tuple[np.ndarray | None, float | None]:
        """The untimed oracle corridor (ground truth) when the method wants one."""
        if self.spec.region != "oracle":
            return None, None
        if problem.ref_path is None:  # no path exists, so the ground-truth corridor is empty
            return np.zeros(free.shape, dtype=bool), 0.0
        from cprpn.data.encoding import corridor_mask

        t0 = time.perf_counter()
        region = corridor_mask(free, np.asarray(problem.ref_path), halfwidth_px=self.halfwidth_px)
        return region, time.perf_counter() - t0

    def display_region(self, free: np.ndarray, problem, attempt: Attempt) -> np.ndarray | None:
        """The region to draw in the examples figure (recomputed untimed for learned planners)."""
        if attempt.region is not None:
            return attempt.region
        if not hasattr(self.planner, "region_from_probability"):
            return None
        prob = self.planner.propose(free, problem.start, problem.goal)
        return self.planner.region_from_probability(free, problem.start, problem.goal, prob)[0]

    def run(self, free: np.ndarray, problem) -> Attempt:
        """Solve one problem and time it (see the module docstring for what is timed)."""
        region, region_s = self.region_for(free, problem)
        kw = {}
        if self._plan_takes_reference and problem.ref_length is not None:
            kw[self.spec.reference_kw] = float(problem.ref_length)
        inference = 0.0
        t0 = time.perf_counter()
        if self.predictor is not None:
            prob = self.predictor.propose(free, problem.start, problem.goal)
            region = self.predictor.region_from_probability(free, problem.start, problem.goal, prob)[0]
            inference = time.perf_counter() - t0
        result = self.planner.plan(free, problem.start, problem.goal, region=region, **kw)
        e2e = time.perf_counter() - t0
        if self.predictor is None:
            inference = float(result.timings.get("inference", 0.0))
        return Attempt(result, e2e, inference, region_s, region)
