"""The defects a new user meets in the first hour of the command line: one rule per
check, no tracebacks (a missing extra, Ctrl-C while starting), a light start-up, planning time
apart from loading, a demo on the README's own map, one-line usage errors, pictures that cost
what the picture costs."""
from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cprpn.cli import main
from cprpn.maps.grid import MAX_ROBOT_RADIUS_M
from cprpn.planning.region_rule import THRESHOLD_RANGE_TEXT

from conftest import SHARED_MAPS

TB3 = (SHARED_MAPS / "ros" / "tb3_sandbox.yaml") if SHARED_MAPS is not None else Path("/nonexistent")
needs_maps = pytest.mark.skipif(not TB3.is_file(), reason="shared maps not found")
HEAVY = ("torch", "ompl", "numba")


@pytest.fixture()
def small_map(tmp_path) -> Path:
    """48 x 64 free map with one block in the middle: (5, 24) does not see (58, 24)."""
    occ = np.zeros((48, 64), dtype=bool)
    occ[10:38, 28:36] = True
    np.save(tmp_path / "m.npy", occ)
    return tmp_path / "m.npy"


def _plan(small_map, *extra) -> int:
    return main(["plan", "--map", str(small_map), "--start", "5,24", "--goal", "58,24",
                 "--robot-radius-m", "0", *extra])


def _one_line(capsys, prefix: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and "usage:" not in err, err
    assert err.count("\n") == 1 and err.startswith(prefix), err
    return err


# --------------------------------------------------------------------- start-up stays light

def _modules_after(code: str, modules: tuple[str, ...] = HEAVY) -> list[str]:
    out = subprocess.run([sys.executable, "-c", f"import sys\n{code}\n"
                          f"print('loaded:', *(m for m in {modules!r} if m in sys.modules))"],
                         capture_output=True, text=True, timeout=120, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()[-1].split()[1:]


def test_building_the_parser_imports_no_heavy_module():
    assert _modules_after("import cprpn.cli; cprpn.cli.build_parser()") == []
    help_only = "import cprpn.cli\ntry:\n    cprpn.cli.main(['--help'])\nexcept SystemExit:\n    pass"
    assert _modules_after(help_only) == []


# what an exact plan does not need (numba itself imports scipy and scipy.linalg: those stay)
NOT_FOR_ASTAR = ("scipy.ndimage", "scipy.sparse", "scipy.spatial", "skimage", "torch", "ompl")


def test_an_astar_plan_imports_only_what_it_needs(small_map):
    library = ("import numpy as np\nimport cprpn.planning.exact\n"
               "from cprpn.planning.problem import Problem\nfrom cprpn.planning.registry import get_planner\n"
               "free = np.ones((8, 8), dtype=bool)\nfree[1:7, 4] = False\n"
               "assert get_planner('astar').solve(Problem(free, (1.0, 1.0), (6.0, 6.0))).success")
    assert _modules_after(library, NOT_FOR_ASTAR) == []
    command = (f"from cprpn.cli import main\nassert main(['plan', '--map', {str(small_map)!r}, '--start', "
               "'5,24', '--goal', '58,24', '--robot-radius-m', '0', '--planner', 'astar']) == 0")
    assert _modules_after(command, NOT_FOR_ASTAR) == []


def test_a_subcommand_still_has_all_its_options():
    from cprpn.cli import build_parser

    args = build_parser().parse_args(["plan", "--map", "m.npy", "--start", "-1.5,-0.5",
                                      "--goal", "1,2", "--budget", "2"])
    assert (args.start, args.budget, args.func.__module__) == ("-1.5,-0.5", 2.0, "cprpn.cli.plan_cmd")


# --------------------------------------------------------------------- Ctrl-C, at any moment

@pytest.mark.parametrize("where", ["cprpn.cli.maps_cmd.register",       # building the parser
                                   "cprpn.cli.plan_cmd.add_arguments",  # a command's options
                                   "cprpn.cli.plan_cmd.run"])           # the command itself
def test_ctrl_c_while_starting_is_one_line_and_130(monkeypatch, capsys, small_map, where):
    def interrupted(*a, **k):
        raise KeyboardInterrupt

    module, name = where.rsplit(".", 1)
    monkeypatch.setattr(importlib.import_module(module), name, interrupted)
    assert _plan(small_map) == 130
    assert capsys.readouterr().err == "cprpn plan: interrupted\n"


# --------------------------------------------------------------------- one rule per check

def test_robot_radius_has_one_rule_everywhere(small_map, tiny_ckpt, tmp_path, capsys):
    bound = f"[0, {MAX_ROBOT_RADIUS_M:g}]"
    too_big = str(MAX_ROBOT_RADIUS_M + 1)
    assert main(["plan", "--map", str(small_map), "--start", "5,24", "--goal", "58,24",
                 "--planner", "astar", "--robot-radius-m", too_big]) == 1
    assert bound in _one_line(capsys, "cprpn plan: error: --robot-radius-m")
    assert main(["demo", "--size", "64", "--weights", str(tiny_ckpt), "--robot-radius-m", "-1",
                 "--out", str(tmp_path / "d.png")]) == 1
    assert bound in _one_line(capsys, "cprpn demo: error: --robot-radius-m")
    assert main(["inflate", "--map", str(small_map), "--radius-m", too_big,
                 "--out", str(tmp_path / "i.npy")]) == 1
    assert bound in _one_line(capsys, "cprpn inflate: error: --radius-m")


def test_threshold_zero_and_the_help_agree(small_map, tiny_ckpt, tmp_path, capsys):
    from cprpn.cli import build_parser

    for cmd in ("plan", "demo"):  # the help states the range the check applies
        parser = build_parser()
        action = next(a for a in parser._actions if a.dest == "command").choices[cmd]
        helps = {a.dest: a.help for a in action._actions}
        assert THRESHOLD_RANGE_TEXT in helps["threshold"], cmd
    assert _plan(small_map, "--planner", "cprpn", "--weights", str(tiny_ckpt), "--threshold", "0") == 0
    assert main(["demo", "--size", "64", "--weights", str(tiny_ckpt), "--backend", "inference_mode",
                 "--threshold", "0", "--out", str(tmp_path / "d.png")]) == 0
    capsys.readouterr()
    for cmd in (["demo", "--size", "64", "--out", str(tmp_path / "e.png")], None):
        argv = cmd or ["plan", "--map", str(small_map), "--start", "5,24", "--goal", "58,24",
                       "--planner", "cprpn"]
        assert main([*argv, "--weights", str(tiny_ckpt), "--threshold", "1.5"]) == 1
        assert THRESHOLD_RANGE_TEXT in _one_line(capsys, f"cprpn {argv[0]}: error: --threshold")


def test_library_plan_defaults_to_the_cli_planner(monkeypatch):
    import inspect

    from cprpn.planning import api

    assert inspect.signature(api.plan).parameters["planner"].default is None
    assert "default_planner" in api.plan.__doc__
    monkeypatch.setattr(api, "default_planner", lambda: "astar")
    free = np.ones((8, 8), bool)
    assert api.plan(free, (0, 0), (7, 7)).planner == "astar"


# --------------------------------------------------------------------- no tracebacks

@pytest.mark.skipif(importlib.util.find_spec("onnxruntime") is not None, reason="onnxruntime is installed")
def test_onnx_backend_without_the_extra_is_one_line(tiny_ckpt, tmp_path, capsys):
    assert main(["demo", "--size", "64", "--weights", str(tiny_ckpt), "--backend", "onnx",
                 "--out", str(tmp_path / "d.png")]) == 1
    assert "[onnx]" in _one_line(capsys, "cprpn demo: error: --backend onnx")
    assert main(["bench", "--quick", "--methods", "cprpn", "--backend", "onnx",
                 "--out", str(tmp_path / "b")]) == 1
    assert "[onnx]" in _one_line(capsys, "cprpn bench: error:")
    assert not (tmp_path / "b").exists()


def test_bench_with_a_file_that_is_no_checkpoint_exits_1(tmp_path, capsys):
    txt = tmp_path / "weights.txt"
    txt.write_text("these are not weights\n")
    assert main(["bench", "--quick", "--methods", "cprpn", "--weights", str(txt),
                 "--out", str(tmp_path / "b")]) == 1
    err = _one_line(capsys, "cprpn bench: error: --weights")
    assert "weights.txt" in err and "checkpoint" in err
    assert not (tmp_path / "b").exists()  # refused before any problem ran


# --------------------------------------------------------------------- usage errors

def test_usage_errors_are_one_line_naming_the_command(small_map, capsys):
    with pytest.raises(SystemExit) as e:
        _plan(small_map, "--bogus")
    assert e.value.code == 1
    assert _one_line(capsys, "cprpn plan: error: ") == "cprpn plan: error: unrecognized arguments: --bogus\n"
    with pytest.raises(SystemExit):
        main(["plan", "--map", str(small_map), "--start", "1,1"])
    assert "--goal" in _one_line(capsys, "cprpn plan: error: the following arguments are required")
    with pytest.raises(SystemExit):
        main(["bench", "merge", "--bogus"])
    _one_line(capsys, "cprpn bench merge: error: ")


@pytest.mark.parametrize("option, value", [("--budget", "-1"), ("--time-limit", "0"),
                                           ("--delta", "-0.5")])
def test_stop_options_name_themselves(small_map, capsys, option, value):
    extra = ["--protocol", "target"] if option == "--delta" else []
    assert _plan(small_map, "--planner", "rrtstar", *extra, f"{option}={value}") == 1
    _one_line(capsys, f"cprpn plan: error: {option} must be")


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs a folder nobody can write (/proc)")
@pytest.mark.parametrize("option", ["--out", "--png"])
def test_unwritable_output_is_refused_before_planning(small_map, monkeypatch, capsys, option):
    from cprpn.planning import registry

    def no_planning(*a, **k):
        raise AssertionError("planned before checking the output")

    monkeypatch.setattr(registry, "get_planner", no_planning)
    assert _plan(small_map, "--planner", "astar", option, "/proc/cprpn-test/p.out") == 1
    err = _one_line(capsys, f"cprpn plan: error: {option} /proc/cprpn-test/p.out: cannot write")
    assert ".tmp" not in err


def test_fsutil_names_the_file_not_its_temporary(tmp_path):
    from cprpn.fsutil import atomic_write

    (tmp_path / "f").write_text("x")
    with pytest.raises(OSError) as e:
        atomic_write(tmp_path / "f" / "a.json", "{}")
    assert str(tmp_path / "f" / "a.json") in str(e.value) and ".tmp" not in str(e.value)


@needs_maps
def test_metre_errors_speak_metres(capsys):
    assert main(["plan", "--map", str(TB3), "--units", "m", "--start", "-100,0.5",
                 "--goal", "1.5,0.5", "--planner", "astar"]) == 1
    err = _one_line(capsys, "cprpn plan: error: start (-100, 0.5) m")
    assert "outside" in err and "x -10..9.2 m" in err


# --------------------------------------------------------------------- timing and the demo

def test_plan_reports_the_solve_apart_from_loading(small_map, tmp_path, capsys):
    out = tmp_path / "p.json"
    assert _plan(small_map, "--planner", "astar", "--out", str(out)) == 0
    line = capsys.readouterr().out
    m = re.search(r"time ([\d.]+) ms \(\+ (\d+) ms start-up\)", line)
    assert m, line
    rep = json.loads(out.read_text())
    assert float(m.group(1)) == pytest.approx(1e3 * rep["timings_s"]["total"], abs=0.06)
    assert rep["load_s"] == pytest.approx(float(m.group(2)) / 1e3, abs=1e-3)


@needs_maps
def test_demo_on_the_readme_map(tiny_ckpt, tmp_path, capsys):
    assert main(["demo", "--map", str(TB3), "--weights", str(tiny_ckpt), "--backend", "inference_mode",
                 "--out", str(tmp_path / "d.png")]) == 0
    out = capsys.readouterr().out
    assert "wrote" in out and "None" not in out
    assert "found inside" in out or "found after" in out or "found by" in out  # the network's query


def test_demo_trivial_query_says_no_region(tiny_ckpt, tmp_path, capsys):
    np.save(tmp_path / "open.npy", np.zeros((32, 32), bool))  # start sees goal: the fast path
    assert main(["demo", "--map", str(tmp_path / "open.npy"), "--weights", str(tiny_ckpt),
                 "--backend", "inference_mode", "--start", "2,2", "--goal", "20,25",
                 "--robot-radius-m", "0", "--out", str(tmp_path / "d.png")]) == 0
    out = capsys.readouterr().out
    assert "straight line" in out and "no region needed" in out and "None" not in out


def test_plan_png_is_titled_and_cropped(tmp_path, monkeypatch, capsys):
    from cprpn import viz

    occ = np.ones((200, 300), dtype=bool)  # a ROS-like map: a small mapped room in a big margin
    occ[80:120, 130:180] = False
    np.save(tmp_path / "room.npy", occ)
    seen = {}
    real = viz.render
    monkeypatch.setattr(viz, "render", lambda *a, **k: seen.update(k) or real(*a, **k))
    assert main(["plan", "--map", str(tmp_path / "room.npy"), "--start", "135,85", "--goal", "175,115",
                 "--robot-radius-m", "0", "--planner", "astar", "--png", str(tmp_path / "p.png")]) == 0
    assert re.fullmatch(r"astar: [\d.]+ px \([\d.]+ m\), [\d.]+ ms", seen["title"]), seen["title"]
    from PIL import Image

    img = np.asarray(Image.open(tmp_path / "p.png").convert("RGB")).astype(int)
    dark = (np.abs(img - np.array([round(255 * c) for c in viz.OBSTACLE_RGB])).max(axis=-1) <= 12)
    assert dark.mean() < 0.25  # the room fills the picture, not the unknown margin (97 % of the map)
