"""Robot models in (x, y, θ) and what every kinematic planner shares: footprints, their
collision checking on the pixel grid, Reeds–Shepp / Dubins curves, and the independent
kinematic path validator (issue 20). A layer beside ``search/``: planners use it, it uses no
planner."""
from cprpn.kinematics.collision import (
    bin_heading, first_collision, footprint_kernels, heading_bin, lookup_valid, pixel_of,
    pose_collides, pose_valid_maps,
)
from cprpn.kinematics.curves import curve_length, sample_curve
from cprpn.kinematics.robot import MODELS, Footprint, Robot, step_px
from cprpn.kinematics.validate import KinematicReport, validate_kinematic_path

__all__ = [
    "MODELS", "Footprint", "KinematicReport", "Robot", "bin_heading", "curve_length",
    "first_collision", "footprint_kernels", "heading_bin", "lookup_valid", "pixel_of",
    "pose_collides", "pose_valid_maps", "sample_curve", "step_px", "validate_kinematic_path",
]
