"""``cprpn build-dataset`` / ``show`` and the library under them: an output path that is a file,
defaults that live in one module, the spawn re-import of an unguarded script, one region rule,
exit codes of the real ``cprpn`` process."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cprpn.cli import build_parser, join_negative_values, main
from cprpn.data import build as build_mod
from cprpn.data.shards import read_manifest
from cprpn.maps.grid import OccupancyGrid
from cprpn.maps.io import save_map

SMALL = ["--n-envs", "1", "--size", "64", "--no-progress"]


def _env() -> dict:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def test_build_dataset_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["build-dataset", "--out", str(f), *SMALL]) == 1
    err = capsys.readouterr().err
    assert "not a folder" in err and "Traceback" not in err


def test_cli_passes_not_given_through(tmp_path, monkeypatch, capsys):
    args = build_parser().parse_args(["build-dataset", "--out", "x", "--n-envs", "1"])
    assert args.pairs is None and args.halfwidth is None and args.envs_per_shard is None
    # the library's constant is the only place the default lives: change it, the CLI follows
    monkeypatch.setattr(build_mod, "PAIRS_PER_ENV", 2)
    assert main(["build-dataset", "--out", str(tmp_path / "ds"), *SMALL]) == 0
    params = read_manifest(tmp_path / "ds")["params"]
    assert params["pairs_per_env"] == 2 and params["halfwidth_px"] == 10.0
    capsys.readouterr()


@pytest.mark.slow
def test_unguarded_script_with_workers_fails_fast(tmp_path):
    script = tmp_path / "build.py"
    script.write_text(textwrap.dedent("""
        import cprpn
        cprpn.build_dataset("ds", n_envs=4, pairs_per_env=1, envs_per_shard=2, size_px=64,
                            workers=2, progress=False)
        print("built")
    """))
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                         text=True, timeout=240)
    assert time.perf_counter() - t0 < 240
    assert res.returncode != 0 and "built" not in res.stdout
    assert "ConfigError" in res.stderr and '__name__ == "__main__"' in res.stderr


def test_show_and_plan_read_region_pictures_by_one_rule(tmp_path, capsys):
    occ = np.zeros((20, 30), dtype=bool)
    mp = save_map(OccupancyGrid(occ), tmp_path / "m.png")
    grey = np.zeros((20, 30), dtype=np.uint8)
    grey[5:15, 5:25] = 100  # looks black; the old show read it as region, plan as none
    Image.fromarray(grey).save(tmp_path / "dim.png")
    png = tmp_path / "s.png"
    assert main(["show", "--map", str(mp), "--region", str(tmp_path / "dim.png"), "--out", str(png)]) == 1
    assert "white" in capsys.readouterr().err
    assert main(["plan", "--map", str(mp), "--start", "6,10", "--goal", "24,10", "--planner", "region",
                 "--region", str(tmp_path / "dim.png"), "--robot-radius-m", "0"]) == 1
    assert "white" in capsys.readouterr().err
    grey[grey > 0] = 255
    Image.fromarray(grey).save(tmp_path / "ok.png")
    assert main(["show", "--map", str(mp), "--region", str(tmp_path / "ok.png"), "--out", str(png)]) == 0
    assert main(["plan", "--map", str(mp), "--start", "6,10", "--goal", "24,10", "--planner", "region",
                 "--region", str(tmp_path / "ok.png"), "--robot-radius-m", "0"]) == 0
    assert "rung 0" in capsys.readouterr().out


def test_join_negative_values():
    assert join_negative_values(["--start", "-1.5,-0.5", "--goal", "1,2"]) == [
        "--start=-1.5,-0.5", "--goal", "1,2"]
    assert join_negative_values(["--x", "-1e-3,2"]) == ["--x=-1e-3,2"]
    # plain negative numbers, option=value and non-numbers are left to argparse
    for argv in (["--seed", "-3"], ["--start=-1,2"], ["--start", "-h"], ["pos", "-1,2"]):
        assert join_negative_values(argv) == argv


def test_real_process_exit_codes(tmp_path):
    def run(*args):
        return subprocess.run(["cprpn", *args], cwd=tmp_path, capture_output=True, text=True,
                              env=_env(), timeout=120)

    r = run("plan", "--map", "x.npy", "--start", "1,1", "--goal", "2,2", "--bogus")
    assert r.returncode == 1 and "unrecognized arguments" in r.stderr  # argparse said 2
    r = run("plan", "--map", str(tmp_path), "--start", "-1,-1", "--goal", "2,2")
    assert r.returncode == 1 and "is a folder" in r.stderr and "Traceback" not in r.stderr
    assert run("--version").returncode == 0
