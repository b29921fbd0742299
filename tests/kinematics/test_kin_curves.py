"""Reeds–Shepp and Dubins curves through OMPL, in pixel coordinates with the issue-20 heading."""
import math

import numpy as np
import pytest

from cprpn.errors import ConfigError
from cprpn.kinematics import curve_length, sample_curve, step_px


def _steps(p):
    return np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))


@pytest.mark.parametrize("model", ["car", "dubins"])
def test_straight_line_ahead(model):
    a, b = (3.0, 4.0, 0.0), (13.0, 4.0, 0.0)
    assert curve_length(model, 5.0, a, b) == pytest.approx(10.0)
    p = sample_curve(model, 5.0, a, b, 0.5)
    assert p.shape == (21, 4)
    assert np.allclose(p[:, 1], 4.0) and np.allclose(p[:, 2], 0.0) and np.all(p[:, 3] == 1)
    assert np.allclose(p[:, 0], np.linspace(3, 13, 21))


def test_straight_reverse_keeps_the_body_heading():
    a, b = (10.0, 4.0, math.pi / 2), (10.0, 9.0, math.pi / 2)  # facing up, backing down
    assert curve_length("car", 5.0, a, b) == pytest.approx(5.0)
    p = sample_curve("car", 5.0, a, b, 0.5)
    assert np.all(p[:, 3] == -1) and np.allclose(p[:, 2], math.pi / 2)
    assert np.allclose(p[:, 0], 10.0) and np.all(np.diff(p[:, 1]) > 0)
    assert curve_length("dubins", 5.0, a, b) > 5.0 + 2 * math.pi * 5.0 - 1e-6  # must loop round


@pytest.mark.parametrize("model", ["car", "dubins"])
@pytest.mark.parametrize("turn", [1, -1])  # left (counter-clockwise on the map), right
def test_quarter_circle(model, turn):
    r = 6.0
    a = (20.0, 20.0, 0.0)
    b = (20.0 + r, 20.0 - turn * r, turn * math.pi / 2)  # left turns go up the image (row - r)
    assert curve_length(model, r, a, b) == pytest.approx(math.pi * r / 2)
    p = sample_curve(model, r, a, b, 0.25)
    centre = np.array([20.0, 20.0 - turn * r])
    assert np.allclose(np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]), r)
    # the heading is the tangent: the next pose lies along step_px(θ)
    ux, uy = step_px(p[:-1, 2])
    d = np.diff(p[:, :2], axis=0)
    assert np.all((d[:, 0] * ux + d[:, 1] * uy) > 0.99 * _steps(p))
    mid = p[len(p) // 2]
    assert mid[2] == pytest.approx(turn * math.pi / 4, abs=0.05)
    assert mid[1] < 20.0 if turn == 1 else mid[1] > 20.0
    assert np.all(p[:, 3] == 1)


def test_reeds_shepp_cusps_are_poses():
    a, b = (30.0, 30.0, 0.0), (30.0, 26.0, 0.0)  # shift sideways: forward, back, forward
    p = sample_curve("car", 10.0, a, b, 0.5)
    assert np.allclose(p[0, :3], a) and np.allclose(p[-1, :3], b)
    assert _steps(p).max() <= 0.5 + 1e-9
    changes = np.flatnonzero(np.diff(p[1:, 3])) + 1  # direction[i] is the step into pose i
    assert len(changes) == 2
    ux, uy = step_px(p[:, 2])
    for i in changes:  # pose i is a cusp: the motion into it and out of it run opposite ways
        into = (p[i, 0] - p[i - 1, 0]) * ux[i] + (p[i, 1] - p[i - 1, 1]) * uy[i]
        out = (p[i + 1, 0] - p[i, 0]) * ux[i] + (p[i + 1, 1] - p[i, 1]) * uy[i]
        assert into * out < 0 and np.sign(into) == p[i, 3] and np.sign(out) == p[i + 1, 3]
    assert np.sum(_steps(p)) == pytest.approx(curve_length("car", 10.0, a, b), rel=1e-3)


def test_samples_are_even_in_arc_length_and_headings_continuous():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = (*rng.uniform(0, 50, 2), rng.uniform(-4, 4))
        b = (*rng.uniform(0, 50, 2), rng.uniform(-4, 4))
        for model in ("car", "dubins"):
            p = sample_curve(model, 8.0, a, b, 0.5)
            assert _steps(p).max() <= 0.5 + 1e-9
            assert np.abs(np.diff(p[:, 2])).max() < 0.5 / 8.0 + 1e-9  # no 2π jumps
            assert math.isclose(math.cos(p[-1, 2] - b[2]), 1.0, abs_tol=1e-9)
            if model == "dubins":
                assert np.all(p[:, 3] == 1)
    assert curve_length("car", 8.0, a, b) <= curve_length("dubins", 8.0, a, b) + 1e-9


def test_holonomic_is_a_straight_line():
    assert curve_length("holonomic", 0.0, (0, 0, 0), (3, 4, 2)) == 5.0
    p = sample_curve("holonomic", 0.0, (0, 0, 3.0), (3, 4, -3.0), 1.0)
    assert p.shape == (6, 4) and np.allclose(p[-1, :2], (3, 4))
    assert p[-1, 2] == pytest.approx(3.0 + (2 * math.pi - 6.0))  # the short way round


def test_bad_arguments():
    with pytest.raises(ConfigError):
        curve_length("tank", 5.0, (0, 0, 0), (1, 1, 0))
    with pytest.raises(ConfigError):
        curve_length("car", 0.0, (0, 0, 0), (1, 1, 0))
    with pytest.raises(ConfigError):
        sample_curve("car", 5.0, (0, 0, 0), (1, 1, 0), 0.0)


def test_sampling_ends_when_a_piece_turns_back_at_its_end():
    """A Reeds–Shepp curve whose cusp bisection lands exactly on the end of a piece: sampling
    used to split that piece into itself forever (found by Hybrid-A*'s analytic expansion)."""
    import signal

    from cprpn.kinematics.curves import sample_curve

    def boom(*_):
        raise TimeoutError("sample_curve did not return")
    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(10)
    try:
        a, b = (462.77633113807696, 172.59775931817958, -0.26895271641916607), (459.0, 170.0, -1.0687836535443471)
        for step in (2.0, 0.5):
            poses = sample_curve("car", 10.0, a, b, step)
            assert np.allclose(poses[-1, :2], b[:2], atol=1e-6) and np.allclose(poses[0, :2], a[:2])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
