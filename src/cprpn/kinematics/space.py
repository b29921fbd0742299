"""The (x, y, θ) state space's conventions, written once: heading bins, angle wrapping, the
sampling step, the turning radius in pixels and the OMPL Reeds–Shepp / Dubins space.

Module-level helpers are compiled where numba kernels call them and plain Python / numpy where
Python calls them (``register_jitable``: the same body, so both give the same numbers):

- :func:`heading_bin` / :func:`bin_heading`: bin i covers [i·2π/n − π/n, i·2π/n + π/n) (bin 0
  centred on θ = 0), its centre heading is i·2π/n in [0, 2π).
- Two wrapping conventions, kept apart on purpose because they differ in their range and in the
  last bits: :func:`wrap_angle` ``(a + π) mod 2π − π`` in [−π, π) (the curves, the validator, the
  path metrics), and :func:`wrap_angle_atan2` ``atan2(sin a, cos a)`` in (−π, π] (the Hybrid-A*
  kernel, the kinematic OMPL planner's returned poses).
- ``SAMPLE_STEP_PX``: how far apart the planners check a motion (reference-point travel).

:class:`StateSpace` is one robot at one resolution (and heading binning): what a planner reads
instead of dividing by the resolution or building an OMPL space itself. OMPL is imported only
when :meth:`StateSpace.ompl_space` is called.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np
from numba.extending import register_jitable

from cprpn.errors import ConfigError
from cprpn.kinematics.robot import Robot

TWO_PI = 2.0 * math.pi
SAMPLE_STEP_PX = 0.5  # the planners check each motion at most this much reference-point travel apart
DEFAULT_HEADING_BINS = 72  # Hybrid-A*'s headings (5° bins)


# --------------------------------------------------------------------------- heading bins
@nb.njit(cache=True, inline="always")
def heading_bin(theta, n_bins):
    """Bin of heading ``theta`` in [0, n_bins): bin i covers [i·2π/n − π/n, i·2π/n + π/n)
    (bin 0 is centred on θ = 0; an upper edge belongs to the next bin)."""
    b = int(math.floor(theta / (TWO_PI / n_bins) + 0.5)) % n_bins
    return b + n_bins if b < 0 else b


@nb.njit(cache=True, inline="always")
def bin_heading(i, n_bins):
    """Centre heading of bin ``i``, in [0, 2π)."""
    return (i % n_bins) * (TWO_PI / n_bins)


# --------------------------------------------------------------------------- angle wrapping
@register_jitable(inline="always")
def wrap_angle(a):
    """``a`` (a number or an array) wrapped to [−π, π) by ``(a + π) mod 2π − π`` (Python's and
    numpy's modulo, the divisor's sign)."""
    return (a + math.pi) % TWO_PI - math.pi


@register_jitable(inline="always")
def wrap_angle_atan2(a):
    """``a`` (a number or an array) wrapped to (−π, π] by ``atan2(sin a, cos a)``: never outside
    the range, but not bit-equal to :func:`wrap_angle` (nor to ``a`` inside it)."""
    return np.arctan2(np.sin(a), np.cos(a))


# --------------------------------------------------------------------------- OMPL
def ompl_state_space(model: str, turning_radius_px: float):
    """A new OMPL ``ReedsSheppStateSpace`` (``car``) or ``DubinsStateSpace`` (``dubins``,
    asymmetric: from a to b, forwards) of the turning radius in pixels, without bounds."""
    from ompl import base as ob

    if model == "car":
        return ob.ReedsSheppStateSpace(turning_radius_px)
    if model == "dubins":
        return ob.DubinsStateSpace(turning_radius_px, False)
    raise ConfigError(f"an OMPL curve space needs a car or dubins model, got {model!r}")


# --------------------------------------------------------------------------- one robot
@dataclass(frozen=True)
class StateSpace:
    """``robot``'s (x, y, θ) space at ``resolution_m`` metres per pixel, headings in ``n_bins``
    bins. Cheap to make; a planner makes one per problem. The OMPL space of :meth:`ompl_space`
    is built on first use and kept (it is mutable: a planner sets its bounds on it)."""

    robot: Robot
    resolution_m: float
    n_bins: int = DEFAULT_HEADING_BINS
    _ompl: list = field(default_factory=list, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.robot, Robot):
            raise ConfigError(f"robot must be a Robot, got {type(self.robot).__name__}")
        try:
            res = float(self.resolution_m)
        except (TypeError, ValueError):
            res = math.nan
        if not (math.isfinite(res) and res > 0):
            raise ConfigError(f"resolution must be a positive number of metres per pixel, got {self.resolution_m!r}")
        if isinstance(self.n_bins, bool) or int(self.n_bins) != self.n_bins or self.n_bins < 1:
            raise ConfigError(f"n_bins must be a positive integer, got {self.n_bins!r}")
        object.__setattr__(self, "resolution_m", res)
        object.__setattr__(self, "n_bins", int(self.n_bins))

    @property
    def model(self) -> str:
        return self.robot.model

    @property
    def turning_radius_px(self) -> float:
        """The minimum turning radius in pixels (0 for a holonomic robot): the robot's own
        :meth:`~cprpn.kinematics.robot.Robot.turning_radius_px`, the one formula."""
        return self.robot.turning_radius_px(self.resolution_m)

    @property
    def circumscribed_radius_px(self) -> float:
        """The footprint's circumscribed radius (about the reference point) in pixels."""
        return self.robot.footprint.circumscribed_radius_m / self.resolution_m

    def bin(self, theta: float) -> int:
        """:func:`heading_bin` of ``theta`` in this space's bins."""
        return heading_bin(theta, self.n_bins)

    def heading(self, i: int) -> float:
        """:func:`bin_heading`: the centre heading of bin ``i``."""
        return bin_heading(i, self.n_bins)

    def ompl_space(self):
        """The OMPL Reeds–Shepp (car) / Dubins (dubins) space of this robot's turning radius in
        pixels, built once per object (ConfigError for a holonomic robot)."""
        if not self._ompl:
            self._ompl.append(ompl_state_space(self.model, self.turning_radius_px))
        return self._ompl[0]
