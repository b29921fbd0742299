"""Robot models in (x, y, θ) and what every kinematic planner shares: the state space's
conventions (heading bins, angle wrapping, sampling step, one :class:`StateSpace` per robot and
resolution), footprints, their collision checking on the pixel grid, Reeds–Shepp / Dubins
curves, and the independent kinematic path validator. A layer beside ``search/``: planners use
it, it uses no planner.

Names are re-exported lazily: a point-robot plan that reads ``cprpn.kinematics.robot`` does
not pull in numba (collision) or OMPL (curves).
"""
from __future__ import annotations

from cprpn._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("first_collision", "footprint_kernels", "lookup_valid",
                     "pixel_of", "pose_collides", "pose_valid_maps"), "collision"),
    **dict.fromkeys(("curve_length", "curve_length_table", "sample_curve"), "curves"),
    **dict.fromkeys(("DEFAULT_FOOTPRINT_M", "DEFAULT_TURNING_RADIUS_M", "MODELS", "Footprint", "Robot", "robot_from_options",
                     "step_px"), "robot"),
    **dict.fromkeys(("DEFAULT_HEADING_BINS", "SAMPLE_STEP_PX", "TWO_PI", "StateSpace", "bin_heading", "heading_bin",
                     "ompl_state_space", "wrap_angle", "wrap_angle_atan2"), "space"),
    **dict.fromkeys(("KinematicReport", "validate_kinematic_path"), "validate"),
}
__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
