"""``cprpn demo``: start/goal given together, the default picture under out/, the reference
named honestly (exact visibility-graph optimum, or Lazy Theta* said as such)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from cprpn.cli import main
from cprpn.cli.demo_cmd import DEMO_OUT
from cprpn.models import build_model, save_checkpoint
from cprpn.planning.metrics import reference_length

from conftest import SHARED_MAPS

RANDOM32 = SHARED_MAPS / "movingai" / "random-32-32-20.map"


def _demo(tiny_ckpt, *extra):
    return main(["demo", "--weights", str(tiny_ckpt), "--backend", "inference_mode", *extra])


@pytest.mark.parametrize("given", [["--start", "10,10"], ["--goal", "10,10"]])
def test_start_without_goal_is_refused(tiny_ckpt, tmp_path, capsys, given):
    assert _demo(tiny_ckpt, "--size", "64", "--out", str(tmp_path / "d.png"), *given) == 1
    err = capsys.readouterr().err
    assert "--start" in err and "--goal" in err and "Traceback" not in err
    assert not (tmp_path / "d.png").exists()


def test_default_picture_goes_to_out(tiny_ckpt, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert _demo(tiny_ckpt, "--size", "64") == 0
    out = capsys.readouterr().out
    assert (tmp_path / DEMO_OUT).is_file() and DEMO_OUT.parts[0] == "out"
    assert not (tmp_path / DEMO_OUT.name).exists()  # not in the folder it was started from
    assert f"wrote {DEMO_OUT}" in out


@pytest.mark.skipif(not RANDOM32.is_file(), reason="shared maps not found")
def test_demo_compares_with_the_exact_optimum(tiny_ckpt, tmp_path, capsys):
    # the case: Theta* finds 15.0 px here, the exact any-angle optimum is 14.216
    assert _demo(tiny_ckpt, "--map", str(RANDOM32), "--out", str(tmp_path / "d.png")) == 0
    out = capsys.readouterr().out
    assert "exact any-angle optimum (visibility graph): 14.216 px" in out
    assert "start (13.0, 16.0), goal (14.0, 30.0)" in out


def test_reference_names_theta_star_when_the_exact_one_is_too_large():
    free = np.ones((40, 40), dtype=bool)
    free[5:35, 18:22] = False
    exact = reference_length(free, (5, 20), (35, 20))
    assert exact.exact and "exact" in exact.label
    approx = reference_length(free, (5, 20), (35, 20), max_corners=0)
    assert not approx.exact and approx.method == "theta-star"
    assert "Lazy Theta*" in approx.label and "optimum" not in approx.label.split("(")[0]
    assert approx.length_px >= exact.length_px - 1e-9


def test_picture_reads_without_the_console(tmp_path):
    from PIL import Image

    from cprpn.viz import FREE_RGB, START_RGB, compose_rgb, render

    free = np.ones((60, 60), dtype=bool)
    free[20:40, 25:35] = False
    # improbable free space is drawn as free space, not in a colour of its own
    img = compose_rgb(free, prob=np.zeros(free.shape))
    assert np.allclose(img[free], FREE_RGB)
    region = np.zeros_like(free)
    region[5:15, 5:55] = True
    out = render(tmp_path / "a.png", free, prob=region * 0.9, region=region, path=[(5, 10), (55, 10)],
                 start=(5, 10), goal=(55, 10), resolution=0.05)
    pic = np.asarray(Image.open(out).convert("RGB")).astype(int)
    strip = pic[-30:]  # below the map: legend (start/goal named) and the scale bar in metres
    green = np.array([int(START_RGB[i:i + 2], 16) for i in (1, 3, 5)])
    assert (np.abs(strip - green).max(axis=-1) <= 30).sum() > 5
    assert (strip.max(axis=-1) < 40)[:, : pic.shape[1] // 3].sum() > 50
    plain = render(tmp_path / "b.png", free, start=(5, 10), goal=(55, 10))
    strip = np.asarray(Image.open(plain).convert("RGB")).astype(int)[-30:]
    assert (strip.max(axis=-1) < 40)[:, : strip.shape[1] // 3].sum() == 0  # no resolution, no bar
