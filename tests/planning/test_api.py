"""The planning entry point, the exact planners, metrics and the ``cprpn plan`` command."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import cprpn
from cprpn.cli import main
from cprpn.errors import ConfigError, InvalidPointError
from cprpn.maps.grid import OccupancyGrid
from cprpn.maps.io import load_map, load_scen
from cprpn.planning.api import default_planner, plan, plan_report
from cprpn.planning.base import INVALID, NO_PATH, NOT_FOUND, OK
from cprpn.planning.exact import AnyAnglePlanner, AStarPlanner
from cprpn.planning.metrics import path_metrics
from cprpn.planning.validate import assert_valid
from cprpn.search.connectivity import free_components


@pytest.fixture(scope="module")
def tb3(shared_maps) -> str:
    return str(shared_maps / "ros" / "tb3_sandbox.yaml")


def _walled():
    """30 x 30 free map with a wall at column 15 open only at rows 25..27."""
    free = np.ones((30, 30), dtype=bool)
    free[:25, 15] = False
    free[28:, 15] = False
    return free


# ----------------------------------------------------------------------------- plan()
def test_plan_with_mask_grid_and_instance():
    free = _walled()
    r1 = plan(free, (3, 3), (27, 3), planner="astar")
    grid = OccupancyGrid(~free, 0.05)
    r2 = plan(grid, (3, 3), (27, 3), planner=AStarPlanner())
    assert r1.status == r2.status == OK
    assert np.array_equal(r1.path, r2.path)
    r3 = plan(free, (3, 3), (27, 3))  # default: the CLI's default planner (the learned one)
    from cprpn.planning.api import default_planner
    assert r3.planner == default_planner() and r3.success
    for r in (r1, r2, r3):
        assert_valid(free, r.path, (3, 3), (27, 3))


def test_plan_rejects_bad_points_and_options():
    free = _walled()
    with pytest.raises(InvalidPointError) as e:
        plan(free, (15, 3), (27, 3))
    assert e.value.name == "start" and "obstacle" in str(e.value)
    with pytest.raises(InvalidPointError) as e:
        plan(free, (3, 3), (40, 3))
    assert e.value.name == "goal" and "outside" in str(e.value)
    # a point on the border between a free and a blocked pixel touches the blocked one
    with pytest.raises(InvalidPointError, match="touching an obstacle"):
        plan(free, (15.5, 3), (27, 3))
    for name in ("region", "astar", "anyangle"):
        res = plan(free, (13.5, 3.5), (27, 3), planner=name)  # on a border between free pixels
        assert_valid(free, res.path, (13.5, 3.5), (27, 3))
    from cprpn.planning.region import RegionPlanner
    assert RegionPlanner().plan(free, (3, 3), (15.5, 3)).status == INVALID
    with pytest.raises(ConfigError):
        plan(free, (3, 3), (27, 3), planner="no-such-planner")
    with pytest.raises(ConfigError):
        plan(free, (3, 3), (27, 3), region=np.ones((3, 3), dtype=bool))
    with pytest.raises(ConfigError):
        plan(free, (3, 3), (27, 3), planner=AStarPlanner(), masked=True)
    with pytest.raises(TypeError):
        plan(free, (3, 3), (27, 3), planner="astar", no_such_option=1)


def test_default_planner_follows_the_shipped_weights():
    weights = Path(cprpn.__file__).parent / "weights"
    if not any(weights.glob("*.pt")):
        assert default_planner() == "anyangle"
    else:
        from cprpn.models.checkpoint import default_weights_path
        assert default_planner() == ("auto" if default_weights_path().is_file() else "anyangle")


# ----------------------------------------------------------------------------- exact planners
def test_astar_matches_moving_ai_optimal_lengths(shared_maps):
    grid = load_map(shared_maps / "movingai" / "rmtst01.map")
    free = grid.free
    rows = [r for r in load_scen(shared_maps / "movingai" / "rmtst01.map.scen") if r.reachable][::40][:12]
    assert len(rows) >= 8
    for row in rows:
        res = AStarPlanner().plan(free, row.start, row.goal)
        assert res.status == OK
        assert res.length_px == pytest.approx(row.optimal_length, abs=1e-3)  # .scen rounds
        assert_valid(free, res.path, row.start, row.goal)
        aa = AnyAnglePlanner().plan(free, row.start, row.goal)
        assert aa.length_px <= res.length_px + 1e-6
        assert_valid(free, aa.path, row.start, row.goal)


def test_exact_planners_status_and_masking():
    free = _walled()
    free[:, 20] = False  # now fully disconnected
    for cls in (AStarPlanner, AnyAnglePlanner):
        assert cls().plan(free, (3, 3), (27, 3)).status == NO_PATH
        bad = cls().plan(free, (20, 3), (27, 3))
        assert bad.status == INVALID and "start" in bad.info["reason"]
    free = _walled()
    region = np.zeros_like(free)
    region[20:28, :] = True
    region[:, 0:6] = True
    region[:, 24:] = True
    for cls in (AStarPlanner, AnyAnglePlanner):
        plain = cls().plan(free, (3, 3), (27, 3))
        masked = cls(masked=True).plan(free, (3, 3), (27, 3), region)
        assert plain.region_px is None and masked.region_px == int((region & free).sum())
        with pytest.raises(ConfigError, match="takes no region"):  # never silently ignored
            cls().plan(free, (3, 3), (27, 3), region)
        assert_valid(free & region, masked.path, (3, 3), (27, 3))
        assert masked.length_px >= plain.length_px - 1e-9
        outside = cls(masked=True).plan(free, (3, 3), (27, 3), np.zeros_like(free))
        assert outside.status == NOT_FOUND and "outside restriction" in outside.info["reason"]
    # fractional points are returned exactly
    res = AnyAnglePlanner().plan(free, (3.3, 2.8), (27.2, 3.4))
    assert_valid(free, res.path, (3.3, 2.8), (27.2, 3.4))


# ----------------------------------------------------------------------------- metrics
def test_metrics_on_hand_made_paths():
    free = np.ones((20, 20), dtype=bool)
    free[3, 5] = False  # obstacle pixel centre (x=5, y=3)
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    m = path_metrics(free, path, reference_length=10.0, resolution=0.05)
    assert m["length_px"] == pytest.approx(20.0)
    assert m["length_m"] == pytest.approx(1.0)
    assert m["ratio"] == pytest.approx(2.0)
    assert m["min_clearance_px"] == pytest.approx(3.0)  # at (5, 0)
    assert m["min_clearance_m"] == pytest.approx(0.15)
    assert m["turns"] == 1 and m["max_turn_deg"] == pytest.approx(90.0)
    assert m["vertices"] == 3
    # clearance between vertices is found by sampling: the segment passes 1.5 px from (5, 3)
    m = path_metrics(free, np.array([[0.0, 1.5], [10.0, 1.5]]))
    assert m["min_clearance_px"] == pytest.approx(1.5) and m["length_m"] is None and m["ratio"] is None
    # a 45 degree turn, a 5 degree bend (below the threshold), a repeated point, a 175 degree turn
    zig = np.array([[0, 0], [1, 1], [2, 1], [3, 1.0875], [4, 1.175], [4, 1.175], [0, 1.175]], dtype=float)
    m = path_metrics(np.ones((5, 5), dtype=bool), zig)
    assert m["turns"] == 2 and m["max_turn_deg"] == pytest.approx(175.0, abs=0.01)
    assert math.isinf(m["min_clearance_px"])
    assert path_metrics(free, path, turn_threshold_deg=95.0)["turns"] == 0


def test_plan_report_has_metrics_and_validation():
    grid = OccupancyGrid(~_walled(), 0.1, (1.0, 2.0))
    res = plan(grid, (3, 3), (27, 3), planner="anyangle")
    rep = plan_report(grid, res, (3, 3), (27, 3), reference_length=res.length_px)
    assert rep["validation"]["ok"] and rep["metrics"]["ratio"] == pytest.approx(1.0)
    assert rep["length_m"] == pytest.approx(res.length_px * 0.1)
    assert len(rep["path_m"]) == len(rep["path_px"])
    json.dumps(rep)


# ----------------------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def tb3_query(tb3):
    """A far-apart free start/goal on the inflated tb3 sandbox, in pixels and metres."""
    grid = load_map(tb3).inflate(0.1)
    labels, _ = free_components(grid.free)
    big = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    cells = np.argwhere(labels == big)
    a = cells[np.argmin(cells[:, 0] + cells[:, 1])]
    b = cells[np.argmax(cells[:, 0] + cells[:, 1])]
    start_px, goal_px = (float(a[1]), float(a[0])), (float(b[1]), float(b[0]))
    start_m, goal_m = grid.pixel_to_world(np.array([start_px, goal_px]))
    return grid, start_px, goal_px, tuple(start_m), tuple(goal_m)


def test_cli_plan_metres_json_png(tmp_path, tb3_query, capsys, tb3):
    grid, start_px, goal_px, start_m, goal_m = tb3_query
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    # tb3's origin is (-10, -10): negative metres need the --opt=value form
    code = main(["plan", "--map", tb3, f"--start={start_m[0]},{start_m[1]}",
                 f"--goal={goal_m[0]},{goal_m[1]}", "--units", "m", "--planner", "region",
                 "--out", str(out), "--png", str(png), "--smooth"])
    line = capsys.readouterr().out.strip()
    assert code == 0
    assert line.startswith("ok") and "rung 0" in line and " m)" in line
    rep = json.loads(out.read_text())
    assert rep["status"] == "ok" and rep["validation"]["ok"] and rep["planner"] == "region"
    assert rep["start_px"] == pytest.approx(list(start_px)) and rep["goal_px"] == pytest.approx(list(goal_px))
    assert rep["path_m"][0] == pytest.approx(list(start_m)) and rep["path_m"][-1] == pytest.approx(list(goal_m))
    assert rep["length_m"] == pytest.approx(rep["length_px"] * 0.05)
    assert rep["info"]["unsmoothed_length_px"] >= rep["length_px"] - 1e-9
    assert_valid(grid.free, np.array(rep["path_px"]), start_px, goal_px, tol=1e-3)
    with Image.open(png) as im:
        assert im.size[0] > 100


def test_cli_plan_default_planner_and_region_file(tmp_path, tb3_query, capsys, tb3):
    grid, start_px, goal_px, _, _ = tb3_query
    region = np.zeros(grid.shape, dtype=bool)  # an empty region file: the ladder's last rung
    np.save(tmp_path / "region.npy", region)
    Image.fromarray(region.astype(np.uint8) * 255).save(tmp_path / "region.png")
    for f in ("region.npy", "region.png"):
        code = main(["plan", "--map", tb3, "--start", f"{start_px[0]},{start_px[1]}",
                     "--goal", f"{goal_px[0]},{goal_px[1]}", "--planner", "region", "--region", str(tmp_path / f)])
        assert code == 0 and "rung 3" in capsys.readouterr().out
    code = main(["plan", "--map", tb3, "--start", f"{start_px[0]},{start_px[1]}",
                 "--goal", f"{goal_px[0]},{goal_px[1]}", "--out", str(tmp_path / "d.json")])
    assert code == 0
    assert json.loads((tmp_path / "d.json").read_text())["planner"] == default_planner()
    capsys.readouterr()


def test_cli_plan_bad_input_exits_1(tmp_path, tb3_query, capsys, tb3):
    grid, _, goal_px, _, _ = tb3_query
    r, c = np.argwhere(~grid.free)[0]
    code = main(["plan", "--map", tb3, "--start", f"{c},{r}", "--goal", f"{goal_px[0]},{goal_px[1]}"])
    err = capsys.readouterr().err
    assert code == 1 and "start" in err and "obstacle" in err and "Traceback" not in err
    code = main(["plan", "--map", tb3, "--start", "1;2", "--goal", "3,4"])
    assert code == 1 and "--start" in capsys.readouterr().err
    sr, sc = np.argwhere(grid.free)[0]
    code = main(["plan", "--map", tb3, "--start", f"{sc},{sr}", "--goal", f"{goal_px[0]},{goal_px[1]}",
                 "--planner", "region", "--region", str(tmp_path / "nope.npy")])
    assert code == 1 and "region" in capsys.readouterr().err


def test_cli_plan_no_path_exits_3(tmp_path, capsys):
    occ = np.zeros((40, 40), dtype=bool)
    occ[:, 20] = True  # a wall: the two halves are disconnected
    np.save(tmp_path / "walled.npy", occ)
    out = tmp_path / "none.json"
    for planner in ("region", "anyangle"):
        code = main(["plan", "--map", str(tmp_path / "walled.npy"), "--start", "5,10", "--goal", "34,10",
                     "--planner", planner, "--robot-radius-m", "0", "--out", str(out)])
        assert code == 3 and capsys.readouterr().out.startswith("no_path")
        rep = json.loads(out.read_text())
        assert rep["status"] == "no_path" and rep["path_px"] == [] and rep["validation"] is None
