"""``cprpn plan`` for a car or dubins robot (issue 20, item 4): poses in, poses out (pixels and
metres, body heading and direction), the kinematic validator in the JSON, the footprint drawn,
and one clear line for every bad option."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cprpn.cli import main
from cprpn.kinematics.robot import Footprint, Robot
from cprpn.kinematics.validate import validate_kinematic_path

from conftest import SHARED_MAPS

TB3 = SHARED_MAPS / "ros" / "tb3_sandbox.yaml"
CAR = ["--robot", "car", "--turning-radius", "0.3", "--footprint", "0.3,0.2"]


@pytest.fixture()
def block_map(tmp_path):
    """100 x 100 px (0.05 m/px as a .npy), a block between (15, 50) and (85, 50)."""
    occ = np.zeros((100, 100), dtype=bool)
    occ[30:70, 45:55] = True
    path = tmp_path / "m.npy"
    np.save(path, occ)
    return path


def _err(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("model", ["car", "dubins"])
def test_a_car_plan_writes_poses_that_the_checker_accepts(block_map, tmp_path, capsys, model):
    out, png = tmp_path / "p.json", tmp_path / "p.png"
    argv = ["plan", "--map", str(block_map), "--start", "15,50,0", "--goal", f"85,50,{math.pi / 2}",
            "--planner", "hybrid-astar", "--robot", model, "--turning-radius", "0.3", "--footprint", "0.3,0.2",
            "--out", str(out), "--png", str(png)]
    assert main(argv) == 0, _err(capsys)
    assert capsys.readouterr().out.startswith("ok")
    rep = json.loads(out.read_text())
    poses = np.array(rep["poses_px"])
    assert poses.shape[1] == 4 and set(np.unique(poses[:, 3])) <= ({1.0, -1.0} if model == "car" else {1.0})
    assert rep["validation"]["ok"] and rep["validation"]["cusps"] == rep["info"]["cusps"]
    assert rep["robot"]["model"] == model and rep["robot_radius_m"] == 0.0  # the footprint is the robot
    assert np.allclose(np.array(rep["poses_m"])[:, 2:], poses[:, 2:])  # θ, direction: frame-free
    assert np.allclose(rep["poses_m"][0][:2], rep["path_m"][0])
    robot = Robot(model, 0.3, Footprint.rectangle(0.3, 0.2))
    free = ~np.load(block_map)
    assert validate_kinematic_path(free, 0.05, robot, poses, (15, 50, 0), (85, 50, math.pi / 2)).ok
    assert png.stat().st_size > 0 and rep["timings_s"]["total"] < rep["load_s"] + 60


@pytest.mark.parametrize("extra, says", [
    (["--start", "15,50", "--goal", "85,50,0"], "--start must be X,Y,THETA"),
    (["--start", "15,50,0", "--goal", "85,50,0", "--robot", "holonomic"], "--turning-radius and --footprint"),
    (["--start", "15,50,0", "--goal", "85,50,0", "--footprint", "0.3"], "--footprint must be L,W"),
    (["--start", "15,50,0", "--goal", "85,50,0", "--turning-radius", "-1"], "turning radius"),
    (["--start", "42,50,0", "--goal", "85,50,0"], "footprint overlaps"),
    (["--start", "15,50,0", "--goal", "85,50,0", "--planner", "astar"], "kinematic planner"),
])
def test_bad_kinematic_options_are_one_line(block_map, capsys, extra, says):
    argv = ["plan", "--map", str(block_map), *CAR, *extra]
    # later options win: --robot holonomic overrides the car
    assert main(argv) == 1
    err = _err(capsys)
    assert says in err and len(err.strip().splitlines()) == 1, err


def test_a_heuristic_weight_makes_the_search_greedier(block_map, tmp_path, capsys):
    runs = {}
    for w in ("1", "1.5"):
        out = tmp_path / f"w{w}.json"
        assert main(["plan", "--map", str(block_map), "--start", "15,50,0", "--goal", "85,50,0", *CAR,
                     "--planner", "hybrid-astar", "--heuristic-weight", w, "--out", str(out)]) == 0, _err(capsys)
        runs[w] = json.loads(out.read_text())
        assert runs[w]["validation"]["ok"]
    assert runs["1.5"]["info"]["expanded"] < runs["1"]["info"]["expanded"]
    assert runs["1.5"]["length_px"] <= 1.5 * runs["1"]["length_px"]
    for extra, says in ((["--heuristic-weight", "0.5"], "must be a number >= 1"),
                        (["--heuristic-weight", "1.2", "--planner", "rs-rrtstar"], "applies to --planner")):
        argv = ["plan", "--map", str(block_map), "--start", "15,50,0", "--goal", "85,50,0", *CAR,
                "--planner", "hybrid-astar", *extra]
        assert main(argv) == 1
        err = _err(capsys)
        assert says in err and len(err.strip().splitlines()) == 1, err


def test_a_heading_needs_a_car(block_map, capsys):
    assert main(["plan", "--map", str(block_map), "--start", "15,50,0", "--goal", "85,50", "--planner",
                 "anyangle"]) == 1
    assert "a heading needs --robot car or dubins" in _err(capsys)


@pytest.mark.skipif(not TB3.is_file(), reason="shared maps not found")
def test_metres_on_a_ros_map(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["plan", "--map", str(TB3), "--units", "m", "--start", "-1.5,-0.5,0", "--goal", "1.5,0.5,0",
                 "--planner", "hybrid-astar", *CAR, "--out", str(out), "--time-limit", "20"]) == 0, _err(capsys)
    rep = json.loads(out.read_text())
    assert rep["poses_m"][0][:3] == pytest.approx([-1.5, -0.5, 0.0], abs=1e-6)
    # the goal pose within the planner's tolerance (1 px = 0.05 m here, 0.05 rad)
    assert math.dist(rep["poses_m"][-1][:2], [1.5, 0.5]) <= 0.05 and abs(rep["poses_m"][-1][2]) <= 0.05
    assert rep["validation"]["ok"]
