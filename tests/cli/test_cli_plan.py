"""``cprpn plan`` as a new user meets it: negative coordinates, bad options, outputs, stop
conditions, the reference ratio, the learned planner's picture (issue 9, section 3)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from PIL import Image

from cprpn.cli import main
from cprpn.maps.grid import ROBOT_RADIUS_M
from cprpn.models import build_model, save_checkpoint
from cprpn.viz import REGION_EDGE_RGB

from conftest import SHARED_MAPS

TB3 = SHARED_MAPS / "ros" / "tb3_sandbox.yaml"
needs_maps = pytest.mark.skipif(not TB3.is_file(), reason="shared maps not found")
# the README's query on tb3_sandbox, in metres
README_QUERY = ["--units", "m", "--start", "-1.5,-0.5", "--goal", "1.5,0.5"]


@pytest.fixture()
def small_map(tmp_path):
    """48 x 64 free map with one block in the middle; (5, 24) and (58, 24) see each other only
    around it."""
    occ = np.zeros((48, 64), dtype=bool)
    occ[10:38, 28:36] = True
    path = tmp_path / "m.npy"
    np.save(path, occ)
    return path


def _plan(small_map, *extra):
    return main(["plan", "--map", str(small_map), "--start", "5,24", "--goal", "58,24",
                 "--robot-radius-m", "0", *extra])


def _err(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


@needs_maps
def test_negative_coordinates_as_written(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["plan", "--map", str(TB3), *README_QUERY, "--planner", "anyangle",
                 "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["path_m"][0] == pytest.approx([-1.5, -0.5]) and rep["path_m"][-1] == pytest.approx([1.5, 0.5])
    assert rep["robot_radius_m"] == ROBOT_RADIUS_M  # not given -> the one default
    assert capsys.readouterr().out.startswith("ok")


@pytest.mark.parametrize("value", ["2", "-1", "nan"])
def test_threshold_outside_0_1_is_bad_input(small_map, tiny_ckpt, capsys, value):
    assert _plan(small_map, "--planner", "cprpn", "--weights", str(tiny_ckpt),
                 f"--threshold={value}") == 1
    assert "threshold" in _err(capsys)


def test_out_is_a_folder_or_under_a_file(small_map, tmp_path, capsys):
    assert _plan(small_map, "--planner", "anyangle", "--out", str(tmp_path)) == 1
    assert "is a folder" in _err(capsys)
    (tmp_path / "f").write_text("x")
    assert _plan(small_map, "--planner", "anyangle", "--png", str(tmp_path / "f" / "a.png")) == 1
    assert "is a file" in _err(capsys)


def test_corrupt_checkpoint_says_so_and_nothing_unsafe(small_map, tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"PK\x03\x04 this is not a checkpoint" * 10)
    assert _plan(small_map, "--planner", "cprpn", "--weights", str(bad)) == 1
    err = _err(capsys)
    assert "not a cprpn checkpoint" in err and "weights_only" not in err
    assert len(err.strip().splitlines()) == 1


def test_map_folder_is_named_as_such(tmp_path, capsys):
    assert main(["plan", "--map", str(tmp_path), "--start", "1,1", "--goal", "2,2"]) == 1
    err = _err(capsys)
    assert "is a folder" in err and "extension" not in err and "no such" not in err


def test_usage_errors_exit_1(small_map, capsys):
    with pytest.raises(SystemExit) as e:
        main(["plan", "--map", str(small_map), "--start", "1,1"])  # --goal missing
    assert e.value.code == 1
    with pytest.raises(SystemExit) as e:
        _plan(small_map, "--planner", "nonsense")
    assert e.value.code == 1 and "invalid choice" in capsys.readouterr().err
    assert main([]) == 1  # no command: help, bad input


def test_reference_fills_ratio_or_the_key_is_absent(small_map, tmp_path, capsys):
    out = tmp_path / "p.json"
    assert _plan(small_map, "--planner", "astar", "--out", str(out)) == 0
    assert "ratio" not in json.loads(out.read_text())["metrics"]
    assert _plan(small_map, "--planner", "astar", "--reference", "--out", str(out)) == 0
    m = json.loads(out.read_text())["metrics"]
    assert m["reference"]["method"] == "visibility-graph" and m["reference"]["exact"]
    assert m["ratio"] == pytest.approx(m["length_px"] / m["reference"]["length_px"])
    assert m["ratio"] > 1.01  # 8-connected A* is longer than the any-angle optimum here
    assert "x optimum" in capsys.readouterr().out


def test_stop_conditions(small_map, tmp_path, capsys):
    out = tmp_path / "p.json"
    assert _plan(small_map, "--planner", "rrtstar", "--protocol", "first", "--out", str(out)) == 0
    first = json.loads(out.read_text())
    assert first["success"]
    assert _plan(small_map, "--planner", "rrtstar", "--protocol", "target", "--time-limit", "5",
                 "--out", str(out)) == 0
    target = json.loads(out.read_text())
    assert target["metrics"]["ratio"] <= 1.05 + 1e-6  # target reached, against the exact optimum
    assert _plan(small_map, "--planner", "informed-rrtstar", "--budget", "0.2", "--out", str(out)) == 0
    assert json.loads(out.read_text())["timings_s"]["total"] >= 0.2
    assert _plan(small_map, "--planner", "anyangle", "--time-limit", "5") == 0
    capsys.readouterr()
    for bad in (["--planner", "astar", "--protocol", "first"],
                ["--planner", "rrtstar", "--protocol", "budget", "--time-limit", "1"],
                ["--planner", "rrtstar", "--protocol", "first", "--budget", "1"],
                ["--planner", "rrtstar", "--time-limit", "-1"]):
        assert _plan(small_map, *bad) == 1, bad
        assert _err(capsys).count("\n") == 1


def _outline_px(png) -> int:
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    edge = np.array([round(255 * c) for c in REGION_EDGE_RGB])
    return int((np.abs(img - edge).max(axis=-1) <= 40).sum())


def test_learned_png_draws_the_region(small_map, tiny_ckpt, tmp_path, capsys):
    # the start does not see the goal, so the network is asked (no straight-line fast path)
    assert _plan(small_map, "--planner", "cprpn", "--weights", str(tiny_ckpt), "--threshold", "0.3",
                 "--png", str(tmp_path / "cprpn.png")) == 0
    assert _plan(small_map, "--planner", "anyangle", "--png", str(tmp_path / "plain.png")) == 0
    # the region's outline (and its legend entry) is drawn; a planner without a region has none
    assert _outline_px(tmp_path / "cprpn.png") > 500 > 50 > _outline_px(tmp_path / "plain.png")


def test_unet_rrtstar_plans_from_the_cli(small_map):
    """The shipped UNet-RRT* through ``cprpn plan``: its warm-up (a 24 px map) and a 48 x 64 map
    both give views smaller than the UNet's pooling depth; the answer is a plan or no path, never
    a traceback."""
    assert _plan(small_map, "--planner", "unet-rrtstar", "--time-limit", "2") in (0, 3)
