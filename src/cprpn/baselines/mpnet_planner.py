"""The MPNet planner (``mpnet`` with a classical fallback, ``mpnet-neural`` without).

MPNet's neural planning (``../shared/BASELINES.md`` §3.1, the authors' ``neuralplanner.py``):

1. Bidirectional planning: two tips, one from the start and one from the goal; the network moves
   them in turn, each toward the other, at most ``max_steps`` (80) predictions. After every step
   a direct link between the tips is tried (steerTo). Dropout stays on (stochastic retries).
   As in MPT's adaptation the link is also tried before the first step.
2. Lazy states contraction: from each state jump to the farthest later state it sees.
3. Feasibility check of every state and edge; if it fails, up to ``replan_rounds`` (10) rounds
   that drop colliding states and rerun bidirectional planning (at most ``replan_steps``, 50)
   between each consecutive pair steerTo cannot join. One failed pair ends replanning.

The network sees the map at the weights' metres per pixel (longer side capped; padded with
blocked pixels to a square the encoder accepts, as in training); every state and edge is checked
on the full-resolution free mask with the project's one segment rule
(:func:`cprpn.search.geometry.los`), so coarse vision never lets a path collide.

Fallback (``fallback=True``; MPNet's published code has none, its journal version names a hybrid):
when the neural stages fail, the states they left are kept where they are free and in the start's
component, and each consecutive pair steerTo cannot join is joined by the exact any-angle planner
(Theta*, as the ``anyangle`` planner), then contracted once more. MPT's adaptation runs OMPL RRT*
between the pair instead; Theta* is chosen because it is complete and proves disconnection, so the
planner stays complete under the same stop condition without a per-segment RRT* budget.

Statuses: OK; NO_PATH when start and goal are not connected (checked first, a proof); TIMEOUT
when the stop condition fired; NOT_FOUND (``mpnet-neural``) when the neural stages used up their
step and replanning budget without a feasible path (``info["neural_failed"]``).
"""
from __future__ import annotations

import time
from itertools import pairwise
from pathlib import Path

import numpy as np
import torch
from torch import nn

from cprpn.baselines.mpnet import MPNet, denormalise, normalise
from cprpn.baselines.checkpoint import baseline_view
from cprpn.data.rescale import downsample_mask, network_shape, to_network_point
from cprpn.errors import ConfigError, WeightsError
from cprpn.maps.grid import point_cell
from cprpn.planning.base import INVALID, NO_PATH, NOT_FOUND, OK, REASON_KEY, TIMEOUT, PlannerBase, PlanResult
from cprpn.planning.exact import pin_endpoints
from cprpn.planning.predictor import DEFAULT_THREADS, view_factor
from cprpn.planning.problem import Problem
from cprpn.planning.stop import Progress, StopCondition, deadline_of, kernel_flag
from cprpn.planning.validate import validate_path
from cprpn.search.connectivity import flood, reachable
from cprpn.search.geometry import FAR, los

Point = tuple[float, float]


class _Stopped(Exception):
    """The stop condition fired (raised between steps, caught in ``solve``)."""


class _View:
    """The network's view of a problem: padded square free map and the point transforms."""

    def __init__(self, problem: Problem, resolution_m: float, max_side: int, min_side: int) -> None:
        self.factor = view_factor(problem, resolution_m, max_side)
        self.map_shape = problem.shape
        self.shape = network_shape(problem.shape, self.factor)
        h, w = self.shape
        self.side = max(h, w, min_side)
        self.offset = np.array([(self.side - w) // 2, (self.side - h) // 2], dtype=float)  # (x, y)
        self.free = np.zeros((self.side, self.side), dtype=np.float32)  # blocked padding
        oy, ox = int(self.offset[1]), int(self.offset[0])
        self.free[oy:oy + h, ox:ox + w] = downsample_mask(problem.free, self.shape)

    def to_unit(self, p: Point) -> np.ndarray:
        """Map pixels -> [-1, 1] on the padded view."""
        v = np.asarray(to_network_point(p, self.map_shape, self.shape)) + self.offset
        return normalise(v, (self.side, self.side))

    def from_unit(self, u: np.ndarray) -> Point:
        """[-1, 1] on the padded view -> map pixels (may lie off the map: then invalid)."""
        v = denormalise(u, (self.side, self.side)) - self.offset
        (hh, ww), (h, w) = self.map_shape, self.shape
        return float((v[0] + 0.5) * ww / w - 0.5), float((v[1] + 0.5) * hh / h - 0.5)


class _Run:
    """One solve: the encoded map, the collision rule on the full-resolution mask, the counters."""

    def __init__(self, model: MPNet, view: _View, free: np.ndarray, stop: StopCondition | None,
                 progress: Progress) -> None:
        self.model, self.view, self.free = model, view, free
        self.stop, self.progress = stop, progress
        self.inference_s = 0.0
        self.predictions = 0
        t = time.perf_counter()
        self.encoding = model.encode(torch.from_numpy(view.free)[None, None])  # (1, F)
        self.inference_s += time.perf_counter() - t

    # -- geometry (full resolution) ----------------------------------------------------------
    def valid(self, p: Point) -> bool:
        """A state is valid when every pixel it touches is free and in the map."""
        return bool(abs(p[0]) < FAR and abs(p[1]) < FAR and los(self.free, p[0], p[1], p[0], p[1]))

    def steer(self, a: Point, b: Point) -> bool:
        """MPNet's steerTo, exact: the straight segment touches only free pixels."""
        return bool(self.valid(a) and self.valid(b) and los(self.free, a[0], a[1], b[0], b[1]))

    def feasible(self, path: list[Point]) -> bool:
        return all(self.steer(a, b) for a, b in pairwise(path))

    def check_stop(self) -> None:
        if self.stop is not None and self.stop(self.progress):
            raise _Stopped

    # -- network ------------------------------------------------------------------------------
    def predict(self, current: Point, goal: Point) -> Point:
        """The network's next state from ``current`` toward ``goal`` (one stop-checked step)."""
        self.check_stop()
        self.progress.iterations += 1
        self.predictions += 1
        x = torch.from_numpy(np.concatenate([self.view.to_unit(current), self.view.to_unit(goal)])
                             .astype(np.float32))[None]
        t = time.perf_counter()
        out = self.model.step(self.encoding, x[:, :2], x[:, 2:])[0].numpy()
        self.inference_s += time.perf_counter() - t
        return self.view.from_unit(out)

    # -- MPNet's stages -----------------------------------------------------------------------
    def bidirectional(self, a: Point, b: Point, max_steps: int) -> tuple[list[Point], bool]:
        """Grow tips from ``a`` and ``b`` in turn until steerTo joins them; (a ... b, joined)."""
        side_a, side_b = [a], [b]
        joined = self.steer(a, b)
        turn = 0
        for _ in range(max_steps):
            if joined:
                break
            if turn == 0:
                side_a.append(self.predict(side_a[-1], side_b[-1]))
            else:
                side_b.append(self.predict(side_b[-1], side_a[-1]))
            turn ^= 1
            joined = self.steer(side_a[-1], side_b[-1])
        return side_a + side_b[::-1], joined

    def contract(self, path: list[Point]) -> list[Point]:
        """Lazy states contraction: from each state, jump to the farthest later state it sees."""
        out = list(path)
        i = 0
        while i < len(out) - 2:
            self.check_stop()  # O(n²) full-resolution segment checks: a deadline between rows
            for j in range(len(out) - 1, i + 1, -1):
                if self.steer(out[i], out[j]):
                    del out[i + 1:j]
                    break
            i += 1
        return out

    def replan(self, path: list[Point], max_steps: int) -> list[Point] | None:
        """One replanning round: drop colliding states, plan neurally between unjoined pairs;
        None when one pair cannot be joined (MPNet then gives up)."""
        kept = [path[0]] + [p for p in path[1:-1] if self.valid(p)] + [path[-1]]
        out = [kept[0]]
        for a, b in pairwise(kept):
            if self.steer(a, b):
                out.append(b)
                continue
            piece, joined = self.bidirectional(a, b, max_steps)
            if not joined:
                return None
            out.extend(piece[1:])
        return out


class MPNetPlanner(PlannerBase):
    """MPNet's neural planner behind the planner contract, with an optional complete fallback.

    ``weights``: an MPNet baseline checkpoint (default: the shipped one); or ``model``, a built
    :class:`~cprpn.baselines.mpnet.MPNet` (tests), viewed at ``resolution_m`` with its longer side
    capped at ``max_input_side``. ``seed`` seeds the dropout noise of each solve (repeatable
    results; the global torch RNG is left as it was). ``threads``: torch intra-op threads
    (default one, as the CP-RPN predictor; 0 keeps torch's setting).
    """

    def __init__(self, weights: str | Path | None = None, model: MPNet | None = None,
                 fallback: bool = True, seed: int = 0, threads: int | None = None, *,
                 max_steps: int = 80, replan_rounds: int = 10, replan_steps: int = 50,
                 resolution_m: float | None = None, max_input_side: int | None = None) -> None:
        for key, val in (("max_steps", max_steps), ("replan_steps", replan_steps)):
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise ConfigError(f"{key} must be a positive integer, got {val!r}")
        if isinstance(replan_rounds, bool) or not isinstance(replan_rounds, int) or replan_rounds < 0:
            raise ConfigError(f"replan_rounds must be a non-negative integer, got {replan_rounds!r}")
        planning: dict = {}
        self.weights_name = "model"
        if model is None:
            model, planning, self.weights_name = _load(weights)
        elif not isinstance(model, MPNet):
            raise ConfigError(f"model must be an MPNet, got {type(model).__name__}")
        self.model = model.eval()
        for m in self.model.modules():  # MPNet never leaves training mode: dropout stays on
            if isinstance(m, nn.Dropout):
                m.train()
        view = baseline_view(planning)
        self.resolution_m = float(resolution_m or view.resolution_m)
        self.max_input_side = int(max_input_side or view.max_input_side)
        self.fallback = bool(fallback)
        self.seed = int(seed)
        self.max_steps, self.replan_rounds, self.replan_steps = max_steps, replan_rounds, replan_steps
        self.name = "mpnet" if self.fallback else "mpnet-neural"
        self._encode_s = 0.0  # measured seconds of view + map encoding (a deadline's first cost)
        threads = DEFAULT_THREADS if threads is None else (None if threads == 0 else threads)
        if threads is not None:
            torch.set_num_threads(int(threads))

    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        """Neural planning, replanning, then (with ``fallback``) Theta* for what remains."""
        t0 = time.perf_counter()
        start, goal = problem.start, problem.goal
        info: dict = {"seed": self.seed, "weights": self.weights_name, "neural_steps": 0,
                      "replan_steps": 0, "replan_rounds": 0, "neural_success": False,
                      "fallback_used": False, "fallback_segments": 0, "fallback_expanded": 0}
        if not reachable(problem.free, start, goal, cancel=kernel_flag(stop)):
            info[REASON_KEY] = "start and goal are not connected in free space"
            return self._result(NO_PATH, t0, {}, info)
        progress = Progress()  # ``stop`` is clocked from the start of solve()
        deadline = deadline_of(stop)
        if deadline is not None and 1.25 * self._encode_s > deadline.remaining_s():
            info[REASON_KEY] = "the map's encoding does not fit in the time left"
            return self._result(TIMEOUT, t0, {}, info)
        t_enc = time.perf_counter()
        view = _View(problem, self.resolution_m, self.max_input_side, self.model.min_input_side)
        info.update(network_input=[view.side, view.side], network_factor=view.factor)
        timings: dict[str, float] = {}
        with torch.random.fork_rng(devices=[]), torch.inference_mode():
            torch.manual_seed(self.seed)
            run = _Run(self.model, view, problem.free, stop, progress)
            spent = time.perf_counter() - t_enc  # the view and the encoder: known before the next solve
            self._encode_s = spent if self._encode_s == 0 else 0.7 * self._encode_s + 0.3 * min(spent, 3 * self._encode_s)
            try:
                path, ok = self._neural(run, start, goal, info)
                timings["neural"] = time.perf_counter() - t0
                if not ok and self.fallback:
                    t1 = time.perf_counter()
                    path = self._fallback(run, path, info)
                    timings["fallback"] = time.perf_counter() - t1
                    ok = True
            except _Stopped:
                timings["inference"] = run.inference_s
                info[REASON_KEY] = "stop condition fired before a path was found"
                return self._result(TIMEOUT, t0, timings, info, run)
        timings["inference"] = run.inference_s
        if not ok:
            info["neural_failed"] = True
            info[REASON_KEY] = ("neural planning used up its steps and replanning rounds without a "
                                "feasible path (no fallback)")
            return self._result(NOT_FOUND, t0, timings, info, run)
        out = np.array(path, dtype=float)
        keep = np.r_[True, np.any(np.diff(out, axis=0) != 0, axis=1)]  # no zero-length hops
        out = out[keep] if keep.sum() >= 2 else out[[0, -1]]             # start == goal: 2 points
        report = validate_path(problem.free, out, start, goal)
        if not report.ok:  # cannot happen: every edge passed the stricter shared check
            info[REASON_KEY] = f"path failed the independent validator: {report.reason}"
            return self._result(INVALID, t0, timings, info, run)
        info["path_vertices"] = len(out)
        return self._result(OK, t0, timings, info, run, out)

    # -- stages -------------------------------------------------------------------------------
    def _neural(self, run: _Run, start: Point, goal: Point, info: dict) -> tuple[list[Point], bool]:
        """MPNet's steps 1-3; returns the last path and whether it is feasible."""
        path, joined = run.bidirectional(start, goal, self.max_steps)
        info["neural_steps"] = run.predictions
        if not joined:
            return path, False  # MPNet replans only a path whose tips met
        path = run.contract(path)
        feasible = run.feasible(path)
        while not feasible and info["replan_rounds"] < self.replan_rounds:
            info["replan_rounds"] += 1
            before = run.predictions
            new = run.replan(path, self.replan_steps)
            info["replan_steps"] += run.predictions - before
            if new is None:
                break
            path = run.contract(new)
            feasible = run.feasible(path)
        info["neural_success"] = feasible
        return path, feasible

    def _fallback(self, run: _Run, path: list[Point], info: dict) -> list[Point]:
        """Keep the valid states of the start's component; Theta* between unjoined pairs."""
        from cprpn.search.anyangle import theta_star

        info["fallback_used"] = True
        w = run.free.shape[1]
        r0, c0 = point_cell(path[0])
        cells, _ = flood(run.free, r0 * w + c0, cancel=kernel_flag(run.stop))  # the start's component
        home = np.zeros(run.free.size, dtype=bool)
        home[cells] = True
        run.check_stop()

        def same_component(p: Point) -> bool:
            return run.valid(p) and bool(home[point_cell(p)[0] * w + point_cell(p)[1]])

        kept = [path[0]] + [p for p in path[1:-1] if same_component(p)] + [path[-1]]

        def should_stop() -> bool:
            run.progress.iterations += 1
            return bool(run.stop is not None and run.stop(run.progress))

        out = [kept[0]]
        for a, b in pairwise(kept):
            if run.steer(a, b):
                out.append(b)
                continue
            run.check_stop()
            res = theta_star(run.free, a, b, should_stop=should_stop)
            info["fallback_segments"] += 1
            info["fallback_expanded"] += int(res.expanded)
            if getattr(res, "stopped", False) or not res.found:  # not found: same component, so stopped
                raise _Stopped
            piece = pin_endpoints(run.free, res.path, a, b)
            out.extend((float(x), float(y)) for x, y in piece[1:])
        return run.contract(out)

    def _result(self, status, t0: float, timings: dict, info: dict, run: _Run | None = None,
                path: np.ndarray | None = None) -> PlanResult:
        # MPT's count: network predictions plus the classical planner's search nodes (here
        # Theta* expansions; MPT counts RRT* vertices)
        info["neural_vertices"] = int(run.predictions) if run is not None else 0
        info["vertices"] = info["neural_vertices"] + int(info.get("fallback_expanded", 0))
        timings = {**timings, "total": time.perf_counter() - t0}
        if path is None:
            return PlanResult(status, planner=self.name, timings=timings, info=info)
        return PlanResult(status, path, planner=self.name, timings=timings, info=info)


def _load(weights: str | Path | None) -> tuple[MPNet, dict, str]:
    """(model, planning meta, file name) of an MPNet checkpoint; WeightsError when unusable."""
    from cprpn.baselines.checkpoint import default_baseline_weights, load_baseline

    path = Path(weights) if weights is not None else default_baseline_weights("mpnet")
    if not path.is_file():
        raise WeightsError(f"MPNet weights not found at {path} (train them with `cprpn train-baseline mpnet`)")
    name, _config, model, meta = load_baseline(path)
    if name != "mpnet" or not isinstance(model, MPNet):
        raise WeightsError(f"{path} holds {name!r} weights, not MPNet's")
    return model, dict((meta or {}).get("planning") or {}), path.name
