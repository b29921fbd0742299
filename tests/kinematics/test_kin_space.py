"""The state space's conventions (cprpn.kinematics.space): wrap ranges, bin edges, the turning
radius in pixels, one OMPL space per StateSpace; the same numbers in Python and in numba."""
import math

import numba as nb
import numpy as np
import pytest

from cprpn.errors import ConfigError
from cprpn.kinematics import Footprint, Robot, robot_from_options
from cprpn.kinematics.space import (
    SAMPLE_STEP_PX, TWO_PI, StateSpace, bin_heading, heading_bin, ompl_state_space, wrap_angle,
    wrap_angle_atan2,
)

CAR = robot_from_options("car", 0.5, (0.5, 0.3))
DUBINS = robot_from_options("dubins", 0.8, None, 0.2)


def test_constants():
    assert TWO_PI == 2 * math.pi and SAMPLE_STEP_PX == 0.5


def test_wrap_angle_is_half_open_minus_pi_to_pi():
    assert wrap_angle(math.pi) == -math.pi  # +pi maps to -pi: [-pi, pi)
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    a = np.random.default_rng(0).uniform(-20, 20, 10_000)
    w = wrap_angle(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    assert np.array_equal(w, (a + np.pi) % (2 * np.pi) - np.pi)  # the formula it replaced, bit for bit
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))


def test_wrap_angle_atan2_is_half_open_minus_pi_excluded():
    assert wrap_angle_atan2(math.pi) == pytest.approx(math.pi)  # +pi stays: (-pi, pi]
    a = np.random.default_rng(1).uniform(-20, 20, 10_000)
    w = wrap_angle_atan2(a)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    assert np.array_equal(w, np.arctan2(np.sin(a), np.cos(a)))


def test_heading_bin_edges():
    n = 72
    w = TWO_PI / n
    assert heading_bin(0.0, n) == 0
    assert heading_bin(0.5 * w, n) == 1            # an upper edge belongs to the next bin
    assert heading_bin(0.5 * w - 1e-12, n) == 0     # (a few ulps from an edge the division decides)
    assert heading_bin(-0.5 * w, n) == 0            # the lower edge belongs to the bin
    assert heading_bin(-0.5 * w - 1e-12, n) == n - 1
    assert heading_bin(TWO_PI, n) == 0 and heading_bin(-TWO_PI + 3 * w, n) == 3
    assert heading_bin(123.0, 1) == 0
    for i in range(n):
        assert heading_bin(bin_heading(i, n), n) == i
        assert 0.0 <= bin_heading(i, n) < TWO_PI
    assert bin_heading(-1, n) == bin_heading(n - 1, n)


def test_heading_bin_is_the_search_kernels_formula():
    """The rule Hybrid-A* used (floor(θ / (2π/n) + 0.5) mod n), also at the edges' last bits."""
    for n in (1, 4, 16, 72):
        w = TWO_PI / n
        for k in range(-2 * n, 2 * n):
            for t in (k * w, (k + 0.5) * w, np.nextafter((k + 0.5) * w, -np.inf), np.nextafter((k + 0.5) * w, np.inf)):
                t = float(t)
                assert heading_bin(t, n) == int(math.floor(t / (2 * math.pi / n) + 0.5)) % n


def test_compiled_and_python_answers_agree():
    @nb.njit
    def probe(a, n):
        return heading_bin(a, n), wrap_angle(a), wrap_angle_atan2(a)

    for a in np.random.default_rng(2).uniform(-20, 20, 500):
        b, w1, w2 = probe(a, 72)
        assert b == heading_bin.py_func(a, 72)
        assert w1 == wrap_angle(a) and w2 == math.atan2(math.sin(a), math.cos(a))


def test_state_space_in_pixels():
    s = StateSpace(CAR, 0.05, 36)
    assert s.turning_radius_px == CAR.turning_radius_m / 0.05 == pytest.approx(10.0)
    assert s.turning_radius_px == CAR.turning_radius_px(0.05)
    assert s.circumscribed_radius_px == CAR.footprint.circumscribed_radius_m / 0.05
    assert s.n_bins == 36 and s.model == "car"
    assert s.bin(TWO_PI / 36) == 1 and s.heading(1) == bin_heading(1, 36)
    assert StateSpace(CAR, 0.05).n_bins == 72
    assert StateSpace(CAR, 0.05, 36) == s and hash(StateSpace(CAR, 0.05, 36)) == hash(s)
    holo = StateSpace(Robot("holonomic", 0.0, Footprint.disk(0.2)), 0.1)
    assert holo.turning_radius_px == 0.0
    with pytest.raises(ConfigError):
        holo.ompl_space()


@pytest.mark.parametrize("bad", [dict(resolution_m=0.0), dict(resolution_m=math.nan), dict(resolution_m="x"),
                                 dict(n_bins=0), dict(n_bins=2.5), dict(n_bins=True), dict(robot="car")])
def test_state_space_refuses_nonsense(bad):
    kw = dict(robot=CAR, resolution_m=0.05, n_bins=72) | bad
    with pytest.raises(ConfigError):
        StateSpace(**kw)


def test_ompl_space_is_built_once_per_object():
    from ompl import base as ob

    s = StateSpace(CAR, 0.05)
    space = s.ompl_space()
    assert isinstance(space, ob.ReedsSheppStateSpace) and s.ompl_space() is space
    assert StateSpace(CAR, 0.05).ompl_space() is not space  # a planner may set bounds on its own
    d = StateSpace(DUBINS, 0.1).ompl_space()
    assert isinstance(d, ob.DubinsStateSpace) and not isinstance(d, ob.ReedsSheppStateSpace)
    a, b = space.allocState(), space.allocState()
    a.setXY(0.0, 0.0)
    a.setYaw(0.0)
    b.setXY(0.0, 0.0)
    b.setYaw(math.pi)  # a turn on the spot: at least half a circle of the radius in pixels
    assert space.distance(a, b) >= math.pi * s.turning_radius_px - 1e-9
    assert isinstance(ompl_state_space("car", 3.0), ob.ReedsSheppStateSpace)
    with pytest.raises(ConfigError):
        ompl_state_space("holonomic", 3.0)
