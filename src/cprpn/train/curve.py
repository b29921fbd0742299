"""Learning curves of the budgeted protocol: time-marked evaluation and the stop rule.

Both trainers (``cprpn train`` and ``cprpn train-baseline``) evaluate the model they are training
at marks of *training* minutes (``--eval-at 7,15,30,45``: wall minutes of training steps, the
evaluations, validations and checkpoints excluded; resumes add up) on one fixed set of
validation problems, with the metric that matters for the method:

=================  =====================================================================
method             metric (``value``, %) and what is recorded beside it
=================  =====================================================================
``unet-rrtstar``,  ``in_mask_success_pct``: the masked baseline planner (OMPL RRT* inside
``mpt-rrtstar``    the network's own mask, never patched: MPT's rule) finds a valid path;
                   ``mask_route_pct``: the mask joins start and goal (a connected route);
                   ``start_goal_in_mask_pct``, ``mask_px_mean``
``mpnet-neural``   ``neural_success_pct``: MPNet's neural planning alone (no classical
                   repair) returns a valid path
``cprpn``          ``rung0_pct``: the learned planner solves inside its raw region (rung 0,
                   Table II's "connectivity accuracy"); ``region_px_mean`` (region ∩ free),
                   ``success_pct`` (with the fallback ladder)
=================  =====================================================================

The problems (:func:`validation_problems`) are the first ``n`` environments of the ``val`` split
(dense forests, seeds 100,000 + k, never trained on and disjoint from the test suites'
200,000+), 480² at 0.05 m/px, inflated by the robot's 0.1 m, one start/goal pair each: the first
of the 25 the dataset builder draws (the bench's rule for ``--suite dense``, on the validation
seeds). Every method sees the same problems whatever its run's seed. The planners are the
registry's (:func:`cprpn.planning.registry.get_planner`), given the model in training (a copy)
and the view it trains on (the shipped files' ``planning``: its metres per pixel, a 320 px
cap); CP-RPN's weights go through a temporary checkpoint into :class:`LearnedPlanner` with the
default fixed 0.5 threshold, as the Table II files ship. Stop: first solution or
``time_limit_s`` (2 s) for RRT*; ``time_limit_s`` for the others. An evaluation leaves the
training untouched: the RNG streams, torch's thread count and the model's mode are restored.

Each evaluation is one JSON line appended to ``<run>/curve.jsonl`` (the file is rewritten
atomically, so a kill leaves the old file or the new one): ``kind`` ("mark" or "end"), ``mark``
(and ``covers``, the marks it stands for), ``minutes`` (training), ``steps``, ``samples``,
``cpu_s`` (process CPU seconds of the training steps), ``wall_s`` (the run's wall seconds, all
invocations), ``eval_s``, ``method``, ``metric``, ``value``, ``metrics`` and the problem set.
A mark already recorded is never evaluated again, so a resumed run keeps its curve.

The stop rule (:func:`protocol_stop`, pure): a run ends at its budget (``--max-minutes`` /
``--max-train-minutes``, 45), or earlier, at an evaluation at or after ``plateau_from`` minutes
(30) with a metric above 0, once the metric improved by less than ``plateau_gain`` points (1)
between each of its last two pairs of evaluations (a plateau).
"""
from __future__ import annotations

import copy
import datetime as _dt
import functools
import json
import math
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cprpn.errors import ConfigError, CprpnError
from cprpn.fsutil import atomic_write

CURVE = "curve.jsonl"
DEFAULT_EVAL_PROBLEMS = 50
EVAL_SPLIT = "val"               # the problems' environment seeds (cprpn.data.splits)
EVAL_SIZE_PX = 480               # map side of the problems (the test suites' size)
EVAL_TIME_LIMIT_S = 2.0          # per problem
EVAL_MAX_INPUT_SIDE = 320        # the view cap of the shipped baseline and ablation files
PLATEAU_FROM_MINUTES = 30.0      # the protocol's earliest plateau stop
PLATEAU_GAIN = 1.0               # points
BUDGET, PLATEAU = "budget", "plateau"

# the planner each trained model is judged by, and its metric
FAMILY_METHOD = {"unet": "unet-rrtstar", "mpt": "mpt-rrtstar", "mpnet": "mpnet-neural", "cprpn": "cprpn"}
PRIMARY_METRIC = {"unet-rrtstar": "in_mask_success_pct", "mpt-rrtstar": "in_mask_success_pct",
                  "mpnet-neural": "neural_success_pct", "cprpn": "rung0_pct"}

Point = tuple[float, float]  # (training minutes, metric value)
Say = Callable[[str], None]


# --- marks and the stop rule (pure) --------------------------------------------------------------

def parse_marks(value: str | Iterable[float] | None) -> list[float]:
    """``"7,15,30,45"`` (or numbers) -> sorted distinct positive minutes; None/"" -> []."""
    if value is None:
        return []
    items = [v for v in value.split(",") if v.strip()] if isinstance(value, str) else list(value)
    try:
        marks = sorted({float(v) for v in items})
    except (TypeError, ValueError):
        raise ConfigError(f"eval marks must be minutes separated by commas, got {value!r}") from None
    if any(not (math.isfinite(m) and m > 0) for m in marks):
        raise ConfigError(f"eval marks must be positive minutes, got {value!r}")
    return marks


def due_marks(marks: Sequence[float], minutes: float, done: Iterable[float]) -> list[float]:
    """The marks reached by ``minutes`` of training and not yet evaluated (ascending)."""
    seen = {float(d) for d in done}
    return [m for m in marks if m <= minutes and float(m) not in seen]


def protocol_stop(points: Sequence[Point], minutes: float, *, budget_minutes: float | None,
                  plateau_from: float | None, min_gain: float = PLATEAU_GAIN) -> str | None:
    """Why the run stops now: :data:`BUDGET` once ``minutes`` >= ``budget_minutes``;
    :data:`PLATEAU` once its last evaluation (of ``points``, (minutes, metric %) in order) came
    at or after ``plateau_from`` minutes with a metric above 0 and the metric rose by less than
    ``min_gain`` points between each of the last two pairs of evaluations; else None.
    ``plateau_from`` None: no plateau stop."""
    if budget_minutes is not None and minutes >= budget_minutes:
        return BUDGET
    if plateau_from is None or len(points) < 3:
        return None
    (_, v0), (_, v1), (m2, v2) = points[-3:]
    if m2 < plateau_from or not v2 > 0:
        return None
    return PLATEAU if (v1 - v0 < min_gain and v2 - v1 < min_gain) else None


def stop_note(reason: str, points: Sequence[Point], minutes: float, metric: str = "metric",
              *, budget_minutes: float | None = None, min_gain: float = PLATEAU_GAIN) -> str:
    """One line saying why the run stopped and where its metric stood."""
    curve = " → ".join(f"{v:g}" for _, v in points[-3:]) if points else "no evaluation"
    if reason == PLATEAU:
        (_, v0), (_, v1), (m2, v2) = points[-3:]
        return (f"plateau at {m2:.1f} min: {metric} {curve} (gains {v1 - v0:+g}, {v2 - v1:+g}; "
                f"each < {min_gain:g} point), stopped at {minutes:.1f} training minutes")
    if reason == BUDGET:
        return (f"budget: {minutes:.1f} of {budget_minutes:g} training minutes; {metric} "
                f"{curve}")
    return f"{reason} at {minutes:.1f} training minutes; {metric} {curve}"


# --- curve.jsonl -----------------------------------------------------------------------------------

def read_curve(path: str | Path) -> list[dict]:
    """The records of a curve file ([] when there is none)."""
    path = Path(path)
    if not path.is_file():
        return []
    out = []
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            raise CprpnError(f"{path}:{i} is not a JSON record; the curve file is damaged") from None
        if not isinstance(rec, dict):
            raise CprpnError(f"{path}:{i} is not a JSON object")
        out.append(rec)
    return out


def append_curve(path: str | Path, record: dict) -> None:
    """Append one record: the whole file is rewritten atomically (old lines + the new one)."""
    path = Path(path)
    old = path.read_text(encoding="utf-8") if path.is_file() else ""
    if old and not old.endswith("\n"):
        old += "\n"
    atomic_write(path, old + json.dumps(record, sort_keys=True) + "\n")


def curve_points(records: Iterable[dict]) -> list[Point]:
    """(minutes, value) of the mark evaluations, in training order (what the stop rule reads)."""
    marks = [r for r in records if r.get("kind") == "mark" and r.get("value") is not None]
    return [(float(r["minutes"]), float(r["value"])) for r in sorted(marks, key=lambda r: r["minutes"])]


# --- the validation problems ----------------------------------------------------------------------

@functools.lru_cache(maxsize=2)
def validation_problems(n: int = DEFAULT_EVAL_PROBLEMS, size_px: int = EVAL_SIZE_PX) -> tuple:
    """The first ``n`` environments of the val split as planning problems (module docstring)."""
    import numpy as np

    from cprpn.data.build import PAIRS_PER_ENV, sample_pairs
    from cprpn.data.splits import PAIR_SALT, check_split_capacity, get_split
    from cprpn.maps.forest import random_forest
    from cprpn.maps.grid import ROBOT_RADIUS_M, inflate_mask
    from cprpn.planning.problem import Problem

    split = get_split(EVAL_SPLIT)
    check_split_capacity(split.name, n)
    out = []
    for k in range(n):
        seed = split.start + k
        grid = random_forest(seed, split.density, size_px=int(size_px))
        free = ~inflate_mask(grid.occupied, ROBOT_RADIUS_M / grid.resolution)
        pairs = sample_pairs(free, np.random.default_rng([seed, PAIR_SALT]), PAIRS_PER_ENV)
        if not pairs:
            continue
        (s, g) = pairs[0]
        out.append(Problem(np.ascontiguousarray(free), tuple(map(float, s)), tuple(map(float, g)),
                           resolution=grid.resolution))
    return tuple(out)


def problem_set_label(n: int, size_px: int) -> str:
    from cprpn.data.splits import get_split

    s = get_split(EVAL_SPLIT).start
    return f"{EVAL_SPLIT} split, dense forests {size_px}² px, env seeds {s}-{s + n - 1}, first pair each"


# --- evaluation -----------------------------------------------------------------------------------

@contextmanager
def isolated():
    """Leave the training as it was: RNG streams (python, numpy, torch, CUDA) and torch threads."""
    import torch

    from cprpn.train.state import rng_state, set_rng_state

    state, threads = rng_state(), torch.get_num_threads()
    try:
        torch.manual_seed(0)  # the evaluation's own stream: same weights, same result
        yield
    finally:
        set_rng_state(state)
        torch.set_num_threads(threads)


def _valid(problem, result) -> bool:
    from cprpn.planning.validate import validate_path

    return bool(result.success and validate_path(problem.free, result.path, problem.start, problem.goal).ok)


def _pct(flags: list[bool]) -> float:
    return round(100.0 * sum(flags) / len(flags), 2) if flags else 0.0


def _mean(xs: list[float]) -> float | None:
    return round(float(sum(xs) / len(xs)), 1) if xs else None


def _masked_metrics(planner, problems, time_limit_s: float) -> dict[str, Any]:
    from cprpn.errors import InvalidPointError
    from cprpn.maps.grid import point_cell
    from cprpn.planning.stop import first_solution, time_limit
    from cprpn.search.connectivity import reachable

    ok, route, ends, px = [], [], [], []
    for p in problems:
        r = planner.solve(p, first_solution() | time_limit(time_limit_s))
        ok.append(_valid(p, r))
        prop = r.proposal if r.proposal is not None else planner.propose(p)
        mask = prop.region
        inside = bool(mask[point_cell(p.start)] and mask[point_cell(p.goal)])
        try:
            joined = inside and reachable(mask, p.start, p.goal)
        except InvalidPointError:
            joined = False
        ends.append(inside)
        route.append(bool(joined))
        px.append(float(mask.sum()))
    return {"in_mask_success_pct": _pct(ok), "mask_route_pct": _pct(route),
            "start_goal_in_mask_pct": _pct(ends), "mask_px_mean": _mean(px)}


def _mpnet_metrics(planner, problems, time_limit_s: float) -> dict[str, Any]:
    from cprpn.planning.stop import time_limit

    ok = [_valid(p, planner.solve(p, time_limit(time_limit_s))) for p in problems]
    return {"neural_success_pct": _pct(ok)}


def _cprpn_metrics(planner, problems, time_limit_s: float) -> dict[str, Any]:
    from cprpn.planning.stop import time_limit

    rung0, ok, px = [], [], []
    for p in problems:
        r = planner.solve(p, time_limit(time_limit_s))
        valid = _valid(p, r)
        ok.append(valid)
        rung0.append(valid and r.rung == 0)
        prop = r.proposal if r.proposal is not None else planner.propose(p)
        if prop is not None:
            px.append(float((prop.region & p.free).sum()))
    return {"rung0_pct": _pct(rung0), "success_pct": _pct(ok), "region_px_mean": _mean(px)}


def evaluate_model(method: str, model, problems: Sequence, *, resolution_m: float,
                   time_limit_s: float = EVAL_TIME_LIMIT_S,
                   max_input_side: int = EVAL_MAX_INPUT_SIDE) -> dict[str, Any]:
    """The metrics of ``model`` (a copy is judged) as ``method`` plans with it on ``problems``,
    seen at ``resolution_m`` m/px with the longer side capped at ``max_input_side``."""
    import torch

    from cprpn.planning.registry import get_planner

    if method not in PRIMARY_METRIC:
        raise ConfigError(f"no evaluation for {method!r}; one of {', '.join(PRIMARY_METRIC)}")
    with isolated():
        net = copy.deepcopy(model).cpu().eval()
        if method == "cprpn":
            from cprpn.models.checkpoint import save_checkpoint
            from cprpn.planning.learned import LearnedPlanner
            from cprpn.planning.predictor import PlanningMeta

            meta = PlanningMeta(resolution_m=resolution_m, max_input_side=max_input_side)
            with tempfile.TemporaryDirectory(prefix="cprpn-eval-") as tmp:
                weights = save_checkpoint(Path(tmp) / "eval.pt", net, planning=meta.to_dict())
                planner = LearnedPlanner(weights, backend="inference_mode", threads=0)
            return _cprpn_metrics(planner, problems, time_limit_s)
        planning = {"resolution_m": resolution_m, "max_input_side": max_input_side}
        if method == "mpnet-neural":
            planner = get_planner(method, model=net, threads=0, **planning)
            return _mpnet_metrics(planner, problems, time_limit_s)
        planner = get_planner(method, model=net, threads=0, planning=planning)
        with torch.inference_mode():
            return _masked_metrics(planner, problems, time_limit_s)


# --- one run's curve ------------------------------------------------------------------------------

@dataclass(frozen=True)
class EvalProtocol:
    """What a run evaluates and when it stops (the trainers' config fields, checked once)."""

    marks: tuple[float, ...] = ()
    n_problems: int = DEFAULT_EVAL_PROBLEMS
    size_px: int = EVAL_SIZE_PX
    time_limit_s: float = EVAL_TIME_LIMIT_S
    plateau_from: float | None = None
    plateau_gain: float = PLATEAU_GAIN
    budget_minutes: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "marks", tuple(parse_marks(self.marks)))
        if isinstance(self.n_problems, bool) or not isinstance(self.n_problems, int) or self.n_problems < 1:
            raise ConfigError(f"eval_problems must be a positive integer, got {self.n_problems!r}")
        if isinstance(self.size_px, bool) or not isinstance(self.size_px, int) or self.size_px < 32:
            raise ConfigError(f"eval_size_px must be an integer of at least 32, got {self.size_px!r}")
        if not self.time_limit_s > 0:
            raise ConfigError(f"eval_time_limit_s must be > 0, got {self.time_limit_s}")
        if not (math.isfinite(self.plateau_gain) and self.plateau_gain > 0):
            raise ConfigError(f"plateau_gain must be > 0 points, got {self.plateau_gain}")
        if self.plateau_from is not None:
            if not self.plateau_from > 0:
                raise ConfigError(f"plateau_from must be > 0 minutes, got {self.plateau_from}")
            if len(self.marks) < 3:
                raise ConfigError("the plateau rule needs at least three eval marks (--eval-at), "
                                  f"got {list(self.marks)}")

    @property
    def active(self) -> bool:
        return bool(self.marks)


class RunCurve:
    """A run's ``curve.jsonl``: which marks are due, the evaluations, the stop rule."""

    def __init__(self, run_dir: str | Path, method: str, protocol: EvalProtocol,
                 resolution_m: float, say: Say = print) -> None:
        if method not in PRIMARY_METRIC:
            raise ConfigError(f"no evaluation for {method!r}")
        self.path = Path(run_dir) / CURVE
        self.method, self.protocol, self.resolution_m, self.say = method, protocol, resolution_m, say
        self.metric = PRIMARY_METRIC[method]
        self.records = read_curve(self.path)

    @property
    def done(self) -> set[float]:
        out: set[float] = set()
        for r in self.records:
            if r.get("kind") == "mark":
                out.update(float(m) for m in r.get("covers") or [r["mark"]])
        return out

    def due(self, minutes: float) -> list[float]:
        return due_marks(self.protocol.marks, minutes, self.done)

    def points(self) -> list[Point]:
        return curve_points(self.records)

    def last_step(self) -> int | None:
        return int(self.records[-1]["steps"]) if self.records else None

    def stop(self, minutes: float) -> str | None:
        p = self.protocol
        return protocol_stop(self.points(), minutes, budget_minutes=p.budget_minutes,
                             plateau_from=p.plateau_from, min_gain=p.plateau_gain)

    def note(self, reason: str, minutes: float) -> str:
        return stop_note(reason, self.points(), minutes, self.metric,
                         budget_minutes=self.protocol.budget_minutes, min_gain=self.protocol.plateau_gain)

    def evaluate(self, model, kind: str, position: dict[str, Any], marks: Sequence[float] = ()) -> dict:
        """Evaluate ``model`` now and append the record; ``position``: minutes, steps, samples,
        cpu_s, wall_s of the run."""
        p = self.protocol
        t0 = time.perf_counter()
        problems = validation_problems(p.n_problems, p.size_px)
        metrics = evaluate_model(self.method, model, problems, resolution_m=self.resolution_m,
                                 time_limit_s=p.time_limit_s)
        rec = {"kind": kind, "mark": max(marks) if marks else None, "covers": list(marks),
               **{k: position[k] for k in ("minutes", "steps", "samples", "cpu_s", "wall_s")},
               "eval_s": round(time.perf_counter() - t0, 3), "method": self.method,
               "metric": self.metric, "value": metrics[self.metric], "metrics": metrics,
               "n_problems": len(problems), "problems": problem_set_label(p.n_problems, p.size_px),
               "time_limit_s": p.time_limit_s,
               "time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        append_curve(self.path, rec)
        self.records.append(rec)
        at = f"mark {rec['mark']:g} min" if marks else kind
        self.say(f"eval ({at}) at {position['minutes']:.2f} training min, step {position['steps']}: "
                 f"{self.metric} {rec['value']:g} "
                 + " ".join(f"{k} {v}" for k, v in metrics.items() if k != self.metric)
                 + f" ({rec['eval_s']:.1f} s)")
        return rec

    def summary(self) -> dict[str, Any]:
        last = self.records[-1] if self.records else None
        return {"curve": str(self.path), "evaluations": len(self.records), "metric": self.metric,
                "final_eval": last}
