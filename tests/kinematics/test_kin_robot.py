"""Robot models and footprints: validation, radii, the heading convention and the polygon."""
import math

import numpy as np
import pytest

from cprpn.errors import ConfigError
from cprpn.kinematics import Footprint, Robot, step_px


def test_step_px_is_ccw_with_y_up():
    assert np.allclose(step_px(0.0), (1.0, 0.0))
    assert np.allclose(step_px(math.pi / 2), (0.0, -1.0))  # "up" on the map is row - 1
    assert np.allclose(step_px(math.pi), (-1.0, 0.0))
    dx, dy = step_px(np.array([0.0, -math.pi / 2]))
    assert np.allclose(dx, [1.0, 0.0]) and np.allclose(dy, [0.0, 1.0])


def test_radii_about_the_reference_point():
    d = Footprint.disk(0.2)
    assert d.inscribed_radius_m == d.circumscribed_radius_m == 0.2
    r = Footprint.rectangle(0.5, 0.3)
    assert r.inscribed_radius_m == pytest.approx(0.15)
    assert r.circumscribed_radius_m == pytest.approx(math.hypot(0.25, 0.15))
    rear = Footprint.rectangle(0.5, 0.3, offset_m=0.2)  # reference point near the rear edge
    assert rear.inscribed_radius_m == pytest.approx(0.05)
    assert rear.circumscribed_radius_m == pytest.approx(math.hypot(0.45, 0.15))
    assert Footprint.rectangle(0.5, 0.3, offset_m=-0.4).inscribed_radius_m == 0.0  # outside


def test_polygon_px_corners_follow_the_heading():
    fp = Footprint.rectangle(0.4, 0.2, offset_m=0.1)  # 8 x 4 px, centre 2 px ahead
    c = fp.polygon_px(10.0, 20.0, 0.0, 0.05)
    assert np.allclose(c, [[16, 18], [8, 18], [8, 22], [16, 22]])  # front-left is row - 2
    up = fp.polygon_px(10.0, 20.0, math.pi / 2, 0.05)  # facing up: the body lies above
    assert np.allclose(up.min(axis=0), [8, 14]) and np.allclose(up.max(axis=0), [12, 22])
    many = fp.polygon_px(np.zeros(5), np.zeros(5), np.linspace(0, 1, 5), 0.05)
    assert many.shape == (5, 4, 2)
    assert np.allclose(many[3], fp.polygon_px(0.0, 0.0, 0.75, 0.05))
    with pytest.raises(ConfigError):
        Footprint.disk(0.2).polygon_px(0, 0, 0, 0.05)


@pytest.mark.parametrize("make", [
    lambda: Footprint.disk(0.0), lambda: Footprint.disk(float("nan")),
    lambda: Footprint.rectangle(0.5, -0.1), lambda: Footprint("triangle", 1.0),
    lambda: Footprint("disk", radius_m=0.2, length_m=0.5),
    lambda: Footprint.rectangle(0.5, 0.3, offset_m=float("inf")),
])
def test_bad_footprints_are_config_errors(make):
    with pytest.raises(ConfigError):
        make()


def test_robot_models():
    fp = Footprint.rectangle(0.5, 0.3)
    assert Robot("car", 0.5, fp).reverse
    assert not Robot("dubins", 0.5, fp).reverse
    assert not Robot("holonomic", 0.0, Footprint.disk(0.2)).reverse
    assert Robot("car", 0.5, fp).turning_radius_px(0.05) == pytest.approx(10.0)
    for model, radius in (("car", 0.0), ("dubins", -1.0), ("holonomic", 0.5), ("tank", 0.5)):
        with pytest.raises(ConfigError, match=r"^[^\n]+$"):
            Robot(model, radius, fp)
    with pytest.raises(ConfigError):
        Robot("car", 0.5, (0.5, 0.3))
