"""The independent kinematic path validator: what passes, and each way a path can fail."""
import math

import numpy as np
import pytest

from cprpn.kinematics import Footprint, Robot, sample_curve, validate_kinematic_path

RES = 0.05
BOX = Footprint.rectangle(0.5, 0.3)  # 10 x 6 px
CAR = Robot("car", 0.5, BOX)         # R = 10 px
DUBINS = Robot("dubins", 0.5, BOX)


def _line(x0, x1, y=30.0, theta=0.0, direction=1.0, step=0.5):
    xs = np.arange(x0, x1 + 1e-9, step) if x1 >= x0 else np.arange(x0, x1 - 1e-9, -step)
    return np.column_stack([xs, np.full_like(xs, y), np.full_like(xs, theta),
                            np.full_like(xs, direction)])


def _arc(radius, sweep, step=0.5, start=(20.0, 40.0, 0.0)):
    """Left arc (counter-clockwise on the map) of the given radius, driven forward."""
    s = np.linspace(0, radius * sweep, max(2, math.ceil(radius * sweep / step) + 1))
    th = start[2] + s / radius
    cx, cy = start[0] - radius * math.sin(start[2]), start[1] - radius * math.cos(start[2])
    return np.column_stack([cx + radius * np.sin(th), cy + radius * np.cos(th), th, np.ones_like(s)])


def _check(free, robot, p, **kw):
    return validate_kinematic_path(free, RES, robot, p, p[0, :3], p[-1, :3], **kw)


@pytest.mark.parametrize("robot", [CAR, DUBINS, Robot("holonomic", 0.0, Footprint.disk(0.15))])
def test_straight_path_passes(robot):
    free = np.ones((60, 60), bool)
    p = _line(10, 50)
    rep = _check(free, robot, p)
    assert rep.ok and rep and rep.first_bad_index == -1
    assert rep.length_px == pytest.approx(40.0) and rep.cusps == 0 and rep.max_curvature_per_px == 0


def test_obstacle_fails_at_the_first_pose_that_touches_it():
    free = np.ones((60, 60), bool)
    free[20:40, 40] = False  # the front edge (x + 5) touches column 40 from x = 34.5
    p = _line(10, 50)
    rep = _check(free, CAR, p)
    assert not rep.ok and "obstacle" in rep.reason
    assert p[rep.first_bad_index, 0] == 34.5
    # between two poses: 1 px steps, the touching sample lies inside step 24 -> 25 (x 34 -> 35)
    p1 = _line(10, 50, step=1.0)
    rep = _check(free, CAR, p1)
    assert rep.first_bad_index == 25 and p1[25, 0] == 35.0


def test_leaving_the_map_fails():
    p = _line(10, 57)  # the front edge reaches the map's right border (59.5) at x = 54.5
    rep = _check(np.ones((60, 60), bool), CAR, p)
    assert not rep.ok and p[rep.first_bad_index, 0] == 54.5


def test_turn_at_the_radius_passes_and_tighter_fails():
    free = np.ones((80, 80), bool)
    ok = _check(free, CAR, _arc(10.0, math.pi / 2))
    assert ok.ok and ok.max_curvature_per_px == pytest.approx(0.1, rel=1e-6)
    assert ok.length_px == pytest.approx(10.0 * math.pi / 2, rel=1e-6)
    tight = _check(free, CAR, _arc(9.0, math.pi / 2))
    assert not tight.ok and "curvature" in tight.reason and tight.first_bad_index == 1
    assert _check(free, CAR, _arc(9.9, math.pi / 2)).ok  # within the 2 % tolerance
    assert _check(free, Robot("holonomic", 0.0, BOX), _arc(3.0, math.pi / 2)).ok


def test_reverse_fails_for_dubins_and_passes_for_a_car():
    free = np.ones((60, 60), bool)
    p = _line(40, 20, direction=-1.0)  # facing +x, backing towards -x
    assert _check(free, CAR, p).ok
    rep = _check(free, DUBINS, p)
    assert not rep.ok and "dubins" in rep.reason and rep.first_bad_index == 0


def test_motion_must_agree_with_heading_and_direction():
    free = np.ones((60, 60), bool)
    backwards = _line(40, 20, direction=1.0)  # says forward, moves backwards
    rep = _check(free, CAR, backwards)
    assert not rep.ok and "forward" in rep.reason and rep.first_bad_index == 1
    sideways = _line(20, 40, theta=math.pi / 2)  # crab walk
    assert not _check(free, CAR, sideways).ok
    assert _check(free, Robot("holonomic", 0.0, Footprint.disk(0.15)), sideways).ok


def test_steps_longer_than_a_pixel_fail():
    p = _line(10, 40, step=1.0)
    p = np.delete(p, 7, axis=0)
    rep = _check(np.ones((60, 60), bool), CAR, p)
    assert not rep.ok and "apart" in rep.reason and rep.first_bad_index == 7


def test_start_and_goal_poses_must_be_met():
    free = np.ones((60, 60), bool)
    p = _line(10, 40)
    assert validate_kinematic_path(free, RES, CAR, p, (10.5, 30.8, 0.04), (40, 30, 0)).ok
    rep = validate_kinematic_path(free, RES, CAR, p, (10, 30, 0.2), (40, 30, 0))
    assert not rep.ok and "start" in rep.reason and rep.first_bad_index == 0
    rep = validate_kinematic_path(free, RES, CAR, p, (10, 30, 0), (42, 30, 0))
    assert not rep.ok and "goal" in rep.reason and rep.first_bad_index == len(p) - 1
    assert validate_kinematic_path(free, RES, CAR, p, (10, 30, 2 * math.pi), (40, 30, 0)).ok


def test_malformed_input_is_a_report_not_an_exception():
    free = np.ones((20, 20), bool)
    assert not validate_kinematic_path(free, RES, CAR, np.zeros((3, 3)), (0, 0, 0), (0, 0, 0)).ok
    p = _line(5, 10, y=10)
    p[2, 0] = np.nan
    assert validate_kinematic_path(free, RES, CAR, p, (5, 10, 0), (10, 10, 0)).first_bad_index == 2
    p = _line(5, 10, y=10)
    p[3, 3] = 0.0
    rep = validate_kinematic_path(free, RES, CAR, p, (5, 10, 0), (10, 10, 0))
    assert not rep.ok and "direction" in rep.reason


@pytest.mark.parametrize("model", ["car", "dubins"])
def test_sampled_curves_pass_on_an_empty_map(model):
    robot = Robot(model, 0.5, BOX)
    free = np.ones((100, 100), bool)
    rng = np.random.default_rng(3)
    cusps = 0
    for _ in range(15):
        a = (*rng.uniform(35, 65, 2), rng.uniform(-math.pi, math.pi))
        b = (*rng.uniform(35, 65, 2), rng.uniform(-math.pi, math.pi))
        p = sample_curve(model, 10.0, a, b, 0.5)
        rep = validate_kinematic_path(free, RES, robot, p, a, b)
        assert rep.ok, rep.reason
        assert rep.length_px == pytest.approx(np.hypot(*np.diff(p[:, :2], axis=0).T).sum(), rel=1e-2)
        cusps += rep.cusps
    assert (cusps > 0) == (model == "car")


def test_parallel_park_counts_two_cusps():
    a, b = (50.0, 50.0, 0.0), (50.0, 46.0, 0.0)
    p = sample_curve("car", 10.0, a, b, 0.5)
    rep = validate_kinematic_path(np.ones((100, 100), bool), RES, CAR, p, a, b)
    assert rep.ok and rep.cusps == 2 and rep.length_px > 4.0


def test_footprint_swing_between_poses_is_checked():
    """A holonomic bar turning in place: both poses are free, the sweep between them is not."""
    bar = Robot("holonomic", 0.0, Footprint.rectangle(10.0, 2.0))  # at 1 m/px
    free = np.ones((40, 40), bool)
    p = np.array([[20.0, 20.0, 0.0, 1.0], [20.0, 20.0, math.pi / 2, 1.0]])
    assert validate_kinematic_path(free, 1.0, bar, p, p[0, :3], p[-1, :3]).ok
    free[16, 23] = False  # on the bar's diagonal at θ = π/4 (towards the upper right)
    rep = validate_kinematic_path(free, 1.0, bar, p, p[0, :3], p[-1, :3])
    assert not rep.ok and rep.first_bad_index == 1
    assert validate_kinematic_path(free, 1.0, bar, p[:1], p[0, :3], p[0, :3]).ok  # one pose
