"""Pictures: render writes a real PNG with the overlays where they belong."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from cprpn.errors import CprpnError
from cprpn.viz import GOAL_RGB, START_RGB, compose_rgb, render


def _hex(c: str) -> np.ndarray:
    return np.array([int(c[i:i + 2], 16) for i in (1, 3, 5)])


def _near(img: np.ndarray, rgb: np.ndarray, tol: int = 30) -> np.ndarray:
    return (np.abs(img[..., :3].astype(int) - rgb).max(axis=-1) <= tol)


def test_compose_colours():
    free = np.ones((10, 12), dtype=bool)
    free[2:4, 2:4] = False
    region = np.zeros_like(free)
    region[6:8, 6:10] = True
    img = compose_rgb(free, region=region)
    assert img.shape == (10, 12, 3)
    assert img[2, 2].sum() < 1.0 and img[0, 0].sum() > 2.5          # obstacles dark, free light
    assert img[6, 6, 2] > img[6, 6, 0] and not np.allclose(img[6, 6], img[0, 0])  # region tinted
    prob = np.zeros(free.shape)
    prob[:, 6:] = 1.0
    shaded = compose_rgb(free, prob=prob)
    assert not np.allclose(shaded[0, 0], shaded[0, 11]) and np.allclose(shaded[2, 2], img[2, 2])


@pytest.mark.parametrize("shape", [(480, 480), (40, 90)])
def test_render_png(tmp_path, shape):
    h, w = shape
    free = np.ones(shape, dtype=bool)
    free[h // 4: h // 2, w // 3: w // 2] = False
    start, goal = (w * 0.1, h * 0.8), (w * 0.9, h * 0.2)
    path = np.array([start, (w * 0.5, h * 0.9), goal])
    out = render(tmp_path / "a.png", free, path=path, start=start, goal=goal, title="test",
                 region=np.roll(free, 3, axis=0) & free)
    img = np.asarray(Image.open(out).convert("RGB"))
    assert out.exists() and not list(tmp_path.glob("*.tmp*"))
    assert max(img.shape[:2]) >= 600  # small maps are enlarged
    # the start marker is green, the goal marker red, each on its side of the picture
    g = np.argwhere(_near(img, _hex(START_RGB)))
    r = np.argwhere(_near(img, _hex(GOAL_RGB)))
    assert len(g) > 20 and len(r) > 20
    assert g[:, 1].mean() < img.shape[1] * 0.3 < img.shape[1] * 0.7 < r[:, 1].mean()
    assert g[:, 0].mean() > r[:, 0].mean()
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20


def test_render_prob_and_several_paths(tmp_path):
    free = np.ones((64, 64), dtype=bool)
    prob = np.linspace(0, 1, 64)[None, :].repeat(64, axis=0)
    out = render(tmp_path / "b.png", free, prob=prob, start=(5, 5), goal=(60, 60),
                 paths={"a": np.array([[5, 5], [60, 60]]), "b": np.array([[5, 5], [5, 60], [60, 60]])})
    with Image.open(out) as im:
        w, h = im.size
    assert w > h  # the colour bar widens the picture
    with pytest.raises(CprpnError, match="shape"):
        render(tmp_path / "c.png", free, region=np.ones((3, 3), bool))
    with pytest.raises(CprpnError):
        render(tmp_path / "c.png", free, path=np.zeros((3, 3)))
    with pytest.raises(CprpnError):
        render(tmp_path / "c.xyz", free)
    assert not (tmp_path / "c.png").exists()


def _render_peak(tmp_path, n: int) -> tuple[float, tuple[int, int]]:
    """Traced peak bytes of one render of an n x n map with probability, region, path, start
    and goal, and the picture's size."""
    import tracemalloc

    free = np.ones((n, n), dtype=bool)
    free[n // 4: n // 2, n // 4: n // 2] = False
    prob = np.zeros((n, n), np.float32)
    prob[n // 3: n // 2, :] = 0.8
    path = np.array([[5.0, n * 0.4], [n - 5.0, n * 0.45]])
    tracemalloc.start()
    try:
        out = render(tmp_path / f"m{n}.png", free, prob=prob, region=prob >= 0.5, path=path,
                     start=path[0], goal=path[-1], resolution=0.05, title="big")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    with Image.open(out) as im:
        return peak, im.size


def test_a_picture_costs_its_pixels_not_the_maps(tmp_path):
    """Issue 19: a 6000² picture took 5.8 GB and 21 s (an RGB float image of the whole map). The
    layers are averaged down to the drawn size first: a 3000² map costs what an 800² one does,
    plus at most two byte-per-cell copies, and gives a picture of the usual size."""
    render(tmp_path / "warm.png", np.ones((40, 40), bool), prob=np.zeros((40, 40)),
           region=np.ones((40, 40), bool), path=[(1, 1), (30, 30)], start=(1, 1), goal=(30, 30),
           resolution=0.05, title="warm-up")  # matplotlib's one-time caches are not the picture's
    small, small_size = _render_peak(tmp_path, 800)
    big, big_size = _render_peak(tmp_path, 3000)
    assert big <= small + 2 * 3000 * 3000, (small / 2**20, big / 2**20)
    assert big < 160 * 2**20  # was over 1.2 GB
    assert big_size == small_size and max(big_size) < 1000


def test_one_palette_for_every_viewer():
    """The CLI pictures' colours, as CSS hex, in one dict the HTTP viewer can serve as is."""
    import re

    from cprpn import viz

    hexes = [v for k, v in viz.COLOURS.items() if not k.endswith("alpha") and k != "paths"]
    hexes += viz.COLOURS["paths"]
    assert all(re.fullmatch(r"#[0-9a-f]{6}", h) for h in hexes), hexes
    assert viz.COLOURS["start"] == viz.START_RGB and viz.COLOURS["paths"][0] == viz.PATH_COLOURS[0]
    assert viz.COLOURS["obstacle"] == "#" + "".join(f"{round(255 * c):02x}" for c in viz.OBSTACLE_RGB)


def test_a_narrow_map_puts_its_legend_below_the_scale_bar(tmp_path):
    """On a tall, narrow map the legend is wider than the room right of the scale bar's label:
    it gets a strip of its own below it instead of covering the label."""
    from cprpn import viz

    free = np.ones((600, 120), dtype=bool)
    path = np.array([[60.0, 20.0], [60.0, 580.0]])
    region = np.zeros_like(free)
    region[:, 40:80] = True
    args = (free, region, None, path, {"other": path + 5}, (60.0, 20.0), (60.0, 580.0), "t", None,
            None, 0.05, False, None, None)
    fig, crowded = viz._figure(*args, strips=1)
    assert crowded
    fig, _ = viz._figure(*args, strips=2)
    renderer = fig.canvas.get_renderer()
    legend = fig.legends[0].get_window_extent(renderer)
    label = next(t for t in fig.texts if t.get_text().endswith(" m")).get_window_extent(renderer)
    assert legend.y1 <= label.y0  # the legend's strip lies wholly below the label's
    wide = np.ones((120, 600), dtype=bool)
    assert not viz._figure(wide, None, None, np.array([[20.0, 60.0], [580.0, 60.0]]), None,
                           (20.0, 60.0), (580.0, 60.0), "t", None, None, 0.05, False, None, None,
                           strips=1)[1]
    out = render(tmp_path / "narrow.png", free, region=region, path=path, start=(60, 20),
                 goal=(60, 580), resolution=0.05)
    with Image.open(out) as two, Image.open(render(tmp_path / "one.png", free, resolution=0.05)) as one:
        assert two.size[1] > one.size[1]  # the extra strip
