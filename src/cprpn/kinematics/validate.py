"""Independent checker of kinematic paths: every path a kinematic planner returns passes it.

A path is (N, 4) poses [x, y, θ, direction] in pixel coordinates (issue-20 heading: θ moves
(cos θ, −sin θ) in (column, row)); ``direction[i]`` is how the robot moves from pose i − 1 to
pose i (+1 forward, −1 reverse; ``direction[0]`` is only checked to be ±1, and for a dubins
robot to be +1). Between consecutive poses the robot is taken to drive the circular arc the two
headings imply (a straight line when they are equal); the checker samples that arc and tests
the footprint exactly (:func:`~cprpn.kinematics.collision.first_collision`), never the
conservative search maps.

Independence: it shares with the planners only the robot model (:mod:`~cprpn.kinematics.robot`)
and the angle arithmetic :func:`cprpn.kinematics.space.wrap_angle` ((a + π) mod 2π − π, the
[−π, π) convention this checker has always used): a definition of what a heading difference is,
not planner code, so a planner bug cannot hide behind it. Its sampling density (``SAMPLE_PX``)
and step limit are its own on purpose, not the planners' ``SAMPLE_STEP_PX``: a check must not
loosen when the checked code does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cprpn.kinematics.collision import first_collision
from cprpn.kinematics.robot import Robot, step_px
from cprpn.kinematics.space import wrap_angle

MAX_STEP_PX = 1.0    # consecutive poses at most this far apart
SAMPLE_PX = 0.5      # collision samples at most this much footprint travel apart (the checker's own)
SLACK_PX = 1e-6      # float noise allowed in the position tests


@dataclass(frozen=True)
class KinematicReport:
    """Outcome of :func:`validate_kinematic_path`. ``first_bad_index`` is -1 when ok, else the
    pose where the first failure shows (for a step between poses i − 1 and i: i)."""

    ok: bool
    reason: str = ""
    first_bad_index: int = -1
    cusps: int = 0                      # direction changes along the path
    length_px: float = 0.0              # travelled length (arcs, not chords)
    max_curvature_per_px: float = 0.0   # largest |Δθ| / arc length over the steps

    def __bool__(self) -> bool:
        return self.ok


def validate_kinematic_path(free: np.ndarray, resolution_m: float, robot: Robot, poses,
                            start, goal, *, pos_tol_px: float = 1.0, angle_tol: float = 0.05,
                            curvature_tol: float = 1.02) -> KinematicReport:
    """Check ``poses`` for ``robot`` on the map ``free`` (bool (H, W), True = free).

    Checks, reported by the earliest pose that fails: shape and finite values; directions ±1
    (+1 only for dubins); the first pose within ``pos_tol_px`` / ``angle_tol`` of ``start``
    (x, y, θ) and the last of ``goal``; each step at most 1 px; the motion along the heading in
    the given direction (car and dubins; a chord off the mean heading by more than
    ``angle_tol`` fails); curvature ``|Δθ| / arc <= curvature_tol / R`` (car and dubins); the
    exact footprint free at every pose and at samples ≤ 0.5 px of footprint travel apart.
    """
    p = np.asarray(poses, dtype=float)
    if p.ndim != 2 or p.shape[1] != 4 or len(p) == 0:
        return KinematicReport(False, f"poses must be an (N, 4) array, got shape {p.shape}", 0)
    bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
    if len(bad):
        return KinematicReport(False, f"pose {bad[0]} is not finite", int(bad[0]))
    x, y, th, d = p.T
    kinematic = robot.model != "holonomic"
    r_px = robot.turning_radius_px(resolution_m) if kinematic else math.inf

    # per step i (poses i - 1 -> i, i >= 1): chord, heading change, travelled arc, curvature
    dx, dy, dth = np.diff(x), np.diff(y), wrap_angle(np.diff(th))
    chord = np.hypot(dx, dy)
    if kinematic:
        arc = chord / np.sinc(dth / (2 * np.pi))  # chord = arc * sin(Δθ/2) / (Δθ/2)
    else:
        arc = chord
    with np.errstate(divide="ignore", invalid="ignore"):
        curv = np.where(arc > 0, np.abs(dth) / arc, np.where(np.abs(dth) > 1e-12, np.inf, 0.0))
    stats = dict(cusps=int(np.count_nonzero(d[2:] != d[1:-1])) if len(p) > 2 else 0,
                 length_px=float(arc.sum()), max_curvature_per_px=float(curv.max(initial=0.0)))

    failures: list[tuple[int, int, str]] = []  # (pose index, order of the check, reason)

    def first(mask: np.ndarray, order: int, reason) -> None:
        """Record the first step i (poses i - 1 -> i) where ``mask`` holds."""
        idx = np.flatnonzero(mask)
        if len(idx):
            i = int(idx[0]) + 1
            failures.append((i, order, reason(i)))

    bad_dir = np.flatnonzero(~np.isin(d, (-1.0, 1.0)))
    if len(bad_dir):
        i = int(bad_dir[0])
        failures.append((i, 0, f"direction of pose {i} is {d[i]:g}, not +1 or -1"))
    if robot.model == "dubins" and np.any(d < 0):
        i = int(np.flatnonzero(d < 0)[0])
        failures.append((i, 1, f"pose {i} reverses, which a dubins robot never does"))
    for name, i, want in (("start", 0, start), ("goal", len(p) - 1, goal)):
        gap = math.hypot(x[i] - want[0], y[i] - want[1])
        turn = abs(float(wrap_angle(np.array(th[i] - want[2]))))
        if gap > pos_tol_px or turn > angle_tol:
            failures.append((i, 2, f"pose {i} misses the {name} ({want[0]:g}, {want[1]:g}, "
                                   f"{want[2]:g}) by {gap:.3g} px and {turn:.3g} rad"))
    first(chord > MAX_STEP_PX + 1e-9, 3,
          lambda i: f"poses {i - 1} and {i} are {chord[i - 1]:.3g} px apart (> {MAX_STEP_PX:g})")
    if kinematic:
        ux, uy = step_px(th[:-1] + dth / 2)  # chord direction of the arc, when driven forward
        along = (dx * ux + dy * uy) * d[1:]
        across = np.abs(dx * uy - dy * ux)
        first((along < -SLACK_PX) | (across > angle_tol * chord + SLACK_PX), 4,
              lambda i: f"step {i - 1} -> {i} does not move "
                        f"{'forward' if d[i] > 0 else 'in reverse'} along the heading")
        limit = curvature_tol / r_px
        first(np.abs(dth) > limit * arc + 1e-9, 5,
              lambda i: f"step {i - 1} -> {i} turns with curvature {curv[i - 1]:.4g}/px "
                        f"(> {limit:.4g}/px, radius {r_px:.4g} px)")

    hit = _first_collision_along(free, resolution_m, robot, x, y, th, d, dth, arc, kinematic)
    if hit >= 0:
        failures.append((hit, 6, f"footprint at or just before pose {hit} overlaps an obstacle "
                                 f"or leaves the map"))
    if failures:
        i, _, reason = min(failures)
        return KinematicReport(False, reason, i, **stats)
    return KinematicReport(True, "", -1, **stats)


def _first_collision_along(free, resolution_m: float, robot: Robot, x, y, th, d, dth, arc,
                           kinematic: bool) -> int:
    """Pose index of the first collision among the poses and the samples of each step (a
    sample inside step i - 1 -> i is reported as i), -1 when none."""
    rho = robot.footprint.circumscribed_radius_m / resolution_m
    travel = arc + rho * np.abs(dth)  # farthest any footprint point moves during the step
    k = np.maximum(1, np.ceil(travel / SAMPLE_PX)).astype(int)  # samples per step, pose i-1 included
    step = np.repeat(np.arange(len(k)), k)                     # which step each sample is on
    f = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / k[step]  # fraction in [0, 1)
    t0, turn = th[:-1][step], dth[step] * f
    if kinematic:
        # arc from pose i-1: chord of length arc·f·sinc at the mean heading, signed by direction
        ux, uy = step_px(t0 + turn / 2)
        reach = d[1:][step] * arc[step] * f * np.sinc(turn / (2 * np.pi))
        sx, sy = x[:-1][step] + reach * ux, y[:-1][step] + reach * uy
    else:
        sx = x[:-1][step] + f * np.diff(x)[step]
        sy = y[:-1][step] + f * np.diff(y)[step]
    sx, sy, st = np.append(sx, x[-1]), np.append(sy, y[-1]), np.append(t0 + turn, th[-1])
    owner = np.append(np.where(f == 0, step, step + 1), len(x) - 1)
    hit = first_collision(free, robot.footprint, resolution_m, sx, sy, st)
    return -1 if hit < 0 else int(owner[hit])
