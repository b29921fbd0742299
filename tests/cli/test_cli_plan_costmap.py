"""``cprpn plan --costmap FILE --cost-penalty W``: planning on a Nav2 costmap, cost-aware, with
the path's cost-weighted length and clearance reported; a bad costmap is one line of bad input."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from cprpn.cli import EXIT_BAD_INPUT, main
from cprpn.planning.smooth import densify
from cprpn.planning.validate import validate_path

H, W = 60, 100
INSCRIBED_PX, INFLATION_PX = 2.0, 12.0
# around a block: the shortest path hugs its inscribed zone, a cost-aware one keeps to the middle
QUERIES = [("5,30", "94,30"), ("5,8", "94,52"), ("10,52", "90,8")]


@pytest.fixture()
def room(tmp_path):
    """(map .npy, costmap .npy, values): a walled room with a block in the middle, and its
    costmap as Nav2's inflation layer makes one (100 lethal, 99 inscribed, decaying cost)."""
    occ = np.zeros((H, W), dtype=bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    occ[16:44, 44:56] = True
    d = distance_transform_edt(~occ)
    cost = np.where(d < INFLATION_PX, np.rint(98 * np.exp(-0.3 * (d - INSCRIBED_PX))), 0).clip(0, 98)
    values = np.where(d <= INSCRIBED_PX, 99, cost).astype(np.int8)
    values[occ] = 100
    np.save(tmp_path / "room.npy", occ)
    np.save(tmp_path / "room-costmap.npy", values)
    return tmp_path / "room.npy", tmp_path / "room-costmap.npy", values


def _plan(tmp_path, room, start, goal, *extra) -> dict:
    out = tmp_path / "plan.json"
    assert main(["plan", "--map", str(room[0]), "--costmap", str(room[1]), "--planner", "astar",
                 "--start", start, "--goal", goal, "--out", str(out), *extra]) == 0
    return json.loads(out.read_text())


def test_cost_aware_paths_keep_clear_and_never_enter_lethal_or_inscribed(tmp_path, room, capsys):
    values = room[2]
    clear = distance_transform_edt(values != 100)
    medians = {}
    for penalty in ("0", "3"):
        got = []
        for start, goal in QUERIES:
            rep = _plan(tmp_path, room, start, goal, "--cost-penalty", penalty)
            path = np.asarray(rep["path_px"])
            assert rep["validation"]["ok"], rep["validation"]
            assert validate_path(values < 99, path, path[0], path[-1]).ok  # none blocked, exactly
            cells = np.rint(densify(path, 0.5)).astype(int)
            assert (values[cells[:, 1], cells[:, 0]] < 99).all()
            cm = rep["costmap"]
            assert cm["cost_penalty"] == float(penalty)
            visited = np.rint(path).astype(int)  # astar's path: the cells it visits
            assert cm["clearance_min_px"] == pytest.approx(clear[visited[:, 1], visited[:, 0]].min())
            assert cm["clearance_median_px"] == pytest.approx(np.median(clear[visited[:, 1], visited[:, 0]]))
            assert cm["cost_length_px"] == pytest.approx(rep["length_px"] + float(penalty) * cm["cell_cost_px"])
            line = capsys.readouterr().out
            assert "cost-weighted length" in line and "clearance min" in line and " m)" in line
            got.append(cm["clearance_median_px"])
        medians[penalty] = float(np.median(got))
    assert medians["3"] > medians["0"], medians


def test_costmap_is_not_inflated_again_unless_asked(tmp_path, room):
    """The inscribed cells are the robot's radius: a start two cells from a wall is free."""
    rep = _plan(tmp_path, room, "3,30", "94,30")
    assert rep["robot_radius_m"] == 0.0
    assert main(["plan", "--map", str(room[0]), "--costmap", str(room[1]), "--planner", "astar",
                 "--start", "3,30", "--goal", "94,30", "--robot-radius-m", "0.2"]) == EXIT_BAD_INPUT


@pytest.mark.parametrize("make, words", [
    (lambda p: None, "no such file"),
    (lambda p: np.save(p, np.zeros((5, 5), np.int8)), "has shape (5, 5)"),
    (lambda p: np.save(p, np.full((H, W), 0.5)), "expected integer values"),
    (lambda p: np.save(p, np.full((H, W), 120, np.int16)), "outside -1..100"),
    (lambda p: p.write_bytes(b"not a numpy file"), "unreadable"),
], ids=["missing", "wrong_shape", "floats", "out_of_range", "garbage"])
def test_bad_costmap_is_one_line_of_bad_input(tmp_path, room, capsys, make, words):
    bad = tmp_path / "bad.npy"
    make(bad)
    assert main(["plan", "--map", str(room[0]), "--costmap", str(bad), "--planner", "astar",
                 "--start", "5,30", "--goal", "94,30"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert words in err and "costmap" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("extra, words", [
    (["--cost-penalty", "2"], "give --costmap"),
    (["--costmap", "C", "--cost-penalty", "-1"], "--cost-penalty must be a number >= 0"),
    (["--costmap", "C", "--cost-penalty", "nan"], "--cost-penalty must be a number >= 0"),
    (["--costmap", "C", "--cost-penalty", "2", "--planner", "anyangle"], "applies to the planners cprpn, auto, cprpn-rrtstar, astar"),
    (["--costmap", "C", "--cost-penalty", "2", "--planner", "astar", "--smooth"], "--smooth would not apply"),
])
def test_bad_cost_penalty_is_bad_input(tmp_path, room, capsys, extra, words):
    extra = [str(room[1]) if a == "C" else a for a in extra]
    args = ["plan", "--map", str(room[0]), "--start", "5,30", "--goal", "94,30", *extra]
    if "--planner" not in extra:
        args += ["--planner", "astar"]
    assert main(args) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1, err


def test_a_car_is_checked_against_the_lethal_cells_not_the_inscribed_ring(tmp_path, room):
    """A car's footprint is checked itself: the inscribed cells (a disk robot's radius) would
    inflate it twice; a pose whose centre is in the ring but whose footprint is clear plans, as
    over HTTP and in the Nav2 server."""
    assert room[2][30, 2] == 99  # the start's centre cell is inscribed
    assert main(["plan", "--map", str(room[0]), "--costmap", str(room[1]), "--planner", "hybrid-astar",
                 "--robot", "car", "--turning-radius", "0.3", "--footprint", "0.1,0.1",
                 "--start", "2,30,0", "--goal", "94,30,0", "--time-limit", "20"]) == 0
