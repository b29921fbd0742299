"""One rule for headings and turning radii everywhere: headings are radians (the CLI also takes
an explicit ``deg`` / ``rad`` suffix), a heading beyond ±2π is degrees typed as radians and is
refused naming the unit; a turning radius above the documented maximum or the map's diagonal
is bad input (exit 1, HTTP 422), not a long search that ends in not_found."""
from __future__ import annotations

import io
import math

import numpy as np
import pytest

from cprpn.cli import main
from cprpn.cli.plan_cmd import parse_xy
from cprpn.errors import ConfigError, InvalidPointError
from cprpn.kinematics.robot import MAX_TURNING_RADIUS_M, robot_from_options
from cprpn.maps.grid import OccupancyGrid
from cprpn.planning.problem import Problem


@pytest.fixture()
def open_map(tmp_path):
    occ = np.zeros((80, 80), dtype=bool)
    occ[30:50, 38:42] = True
    path = tmp_path / "open.npy"
    np.save(path, occ)
    return path


def test_cli_headings_take_an_explicit_unit():
    assert parse_xy("1,2,90deg", "start", True) == pytest.approx((1.0, 2.0, math.pi / 2))
    assert parse_xy("1,2,1.5rad", "start", True) == (1.0, 2.0, 1.5)
    assert parse_xy("1,2, -45DEG", "start", True) == pytest.approx((1.0, 2.0, -math.pi / 4))
    with pytest.raises(ConfigError, match="THETA in radians, or e.g. 90deg"):
        parse_xy("1,2,90degrees", "start", True)


def test_a_heading_beyond_two_pi_is_refused_naming_the_unit():
    free = np.ones((20, 20), dtype=bool)
    robot = robot_from_options("car", 0.1, (0.2, 0.1))
    with pytest.raises(ConfigError, match=r"start heading 90 is outside \[-2π, 2π\]: headings are radians"):
        Problem(free, (5.0, 5.0, 90.0), (15.0, 15.0, 0.0), resolution=0.05, robot=robot)
    p = Problem(free, (5.0, 5.0, -2 * math.pi), (15.0, 15.0, 2 * math.pi), resolution=0.05, robot=robot)
    assert p.start_heading == pytest.approx(0.0, abs=1e-9)


def test_cli_refuses_degrees_typed_as_radians_and_takes_them_with_the_suffix(open_map, capsys):
    car = ["--robot", "car", "--turning-radius", "0.3", "--footprint", "0.3,0.2", "--planner",
           "hybrid-astar", "--time-limit", "5"]
    assert main(["plan", "--map", str(open_map), "--start", "10,40,90", "--goal", "70,40,180", *car]) == 1
    assert "headings are radians" in capsys.readouterr().err
    assert main(["plan", "--map", str(open_map), "--start", "10,40,90deg", "--goal", "70,40,90deg", *car]) == 0


def test_turning_radius_bounds():
    with pytest.raises(ConfigError, match=f"above the {MAX_TURNING_RADIUS_M:g} m maximum"):
        robot_from_options("car", 1e9, (0.5, 0.3))
    robot = robot_from_options("car", 50.0, (0.5, 0.3))
    with pytest.raises(ConfigError, match="does not fit the 4 x 4 m map"):
        Problem(np.ones((80, 80), dtype=bool), (5.0, 5.0, 0.0), (70.0, 70.0, 0.0), resolution=0.05, robot=robot)


def test_cli_turning_radius_too_large_is_one_line_exit_1(open_map, capsys):
    assert main(["plan", "--map", str(open_map), "--robot", "car", "--turning-radius", "1e9",
                 "--start", "10,40,0", "--goal", "70,40,0"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "turning radius" in err and "Traceback" not in err


def test_a_blocked_start_says_inflation_only_when_the_map_was_inflated():
    occ = np.zeros((20, 20), dtype=bool)
    occ[5, 5] = True
    grid = OccupancyGrid(occ, 0.05)
    with pytest.raises(InvalidPointError) as bare:
        Problem(grid.inflate(0.0), (5.0, 5.0), (15.0, 15.0))
    assert "inflation" not in str(bare.value)
    with pytest.raises(InvalidPointError, match=r"after inflation by 0.1 m"):
        Problem(grid.inflate(0.1), (6.0, 6.0), (15.0, 15.0))


def test_http_refuses_the_same_mistakes_with_422():
    pytest.importorskip("httpx2")
    from fastapi.testclient import TestClient

    from cprpn.serve import Limits, create_app

    with TestClient(create_app(Limits(workers=1, request_timeout_s=30.0), maps_dir=None)) as c:
        buf = io.BytesIO()
        np.save(buf, np.zeros((80, 80), dtype=bool))
        up = c.post("/v1/maps", files=[("files", ("open.npy", buf.getvalue()))])
        assert up.status_code in (200, 201), up.text
        map_id = up.json()["id"]
        car = {"map_id": map_id, "robot": "car", "turning_radius_m": 0.3, "footprint_m": [0.3, 0.2],
               "planner": "hybrid-astar", "time_limit": 5}
        resp = c.post("/v1/plan", json={**car, "start": [10, 40, 90], "goal": [70, 40, 0]})
        assert resp.status_code == 422 and "headings are radians" in resp.json()["error"]
        resp = c.post("/v1/plan", json={**car, "turning_radius_m": 1e9, "start": [10, 40, 0], "goal": [70, 40, 0]})
        assert resp.status_code == 422 and "turning radius" in resp.json()["error"]
