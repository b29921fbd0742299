"""The viewer in a real headless Chromium (Debian's, driven by Playwright; no browser download):
click start and goal on a shared map, see the path drawn, switch planners; a screenshot is saved
under out/test-artifacts/ and its path printed."""
from pathlib import Path

import numpy as np
import pytest

sync_api = pytest.importorskip("playwright.sync_api")

from cprpn.bench.suites import default_maps_dir
from cprpn.maps.io import load_map

SHARED = default_maps_dir()
pytestmark = pytest.mark.skipif(SHARED is None, reason="shared maps not found")
SCREENSHOT = Path(__file__).resolve().parents[2] / "out" / "test-artifacts" / "viewer.png"
# flags for a root, offline, headless machine: no sandbox, no GPU, no calls home
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
PATH_RGB = (0x15, 0x65, 0xC0)  # the viewer's path colour (#1565c0)


@pytest.fixture(scope="module")
def page(live_server, chromium):
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
        pg = browser.new_page(viewport={"width": 1280, "height": 900})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.errors = errors
        yield pg
        browser.close()


def _click_pixel(pg, x: float, y: float) -> None:
    cx, cy = pg.evaluate(f"window.cprpnViewer.pixelToClient({x}, {y})")
    pg.mouse.click(cx, cy)


def _finished(pg, runs: int, timeout_ms: int = 60000) -> str:
    pg.wait_for_function(f"window.cprpnViewer.state.runs >= {runs} && "
                         "['done', 'no-path', 'error'].includes(document.body.dataset.state)",
                         timeout=timeout_ms)
    return pg.evaluate("document.body.dataset.state")


def test_click_start_and_goal_draws_the_path(page, live_server, capsys):
    grid = load_map(SHARED / "ros" / "tb3_sandbox.yaml").inflate(0.1)
    (sx, sy), (gx, gy) = np.floor(grid.world_to_pixel(np.array([[-1.5, -0.5], [1.5, 0.5]])))
    assert grid.free[int(sy), int(sx)] and grid.free[int(gy), int(gx)]
    page.goto(f"{live_server}/?map=ros-tb3_sandbox")
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30000)
    assert page.input_value("#map-select") == "ros-tb3_sandbox"
    _click_pixel(page, sx, sy)
    _click_pixel(page, gx, gy)
    assert _finished(page, 1) == "done", page.text_content("#status")
    assert "cprpn: ok" in page.text_content("#status")
    points = int(page.get_attribute("#map-canvas", "data-path-points"))
    assert points >= 2
    # a pixel on the drawn path has the path colour; the timings table lists the stages
    path = page.evaluate("window.cprpnViewer.state.results['cprpn'].path_px")
    mx, my = (np.asarray(path[0]) + np.asarray(path[1])) / 2
    rgb = page.evaluate(f"""(() => {{
        const c = document.getElementById('map-canvas'), s = window.cprpnViewer.state.scale;
        return Array.from(c.getContext('2d').getImageData(
            Math.floor(({mx} + 0.5) * s), Math.floor(({my} + 0.5) * s), 1, 1).data.slice(0, 3));
    }})()""")
    assert np.abs(np.asarray(rgb) - PATH_RGB).max() < 40, rgb
    stages = page.locator("#timings tr td:first-child").all_text_contents()
    assert {"inference", "planner", "total"} <= set(stages)
    assert page.evaluate("window.cprpnViewer.state.layers.region !== null")
    # switch planner: the same query is planned again, and both runs are listed
    page.select_option("#planner-select", "astar")
    assert _finished(page, 2) == "done"
    assert page.locator("#history tbody tr").count() == 2
    assert "astar: ok" in page.text_content("#status")
    page.select_option("#planner-select", "cprpn")
    assert _finished(page, 3) == "done"
    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOT), full_page=True)
    assert SCREENSHOT.stat().st_size > 10_000
    assert not page.errors, page.errors
    with capsys.disabled():
        print(f"\nviewer screenshot: {SCREENSHOT}")


def test_bad_click_shows_the_reason(page, live_server):
    page.goto(f"{live_server}/?map=ros-tb3_sandbox")
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30000)
    _click_pixel(page, 0, 0)  # unknown space: occupied
    _click_pixel(page, 5, 5)
    assert _finished(page, 0) == "error"
    assert "obstacle" in page.text_content("#status")


def test_upload_a_ros_map_from_the_page(page, live_server):
    page.goto(live_server + "/")
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30000)
    page.set_input_files("#upload-files", [str(SHARED / "ros" / "lse_arena.yaml"),
                                           str(SHARED / "ros" / "lse_arena.pgm")])
    page.click("#upload-form button[type=submit]")
    page.wait_for_function("document.getElementById('map-select').value.startsWith('u-') && "
                           "document.body.dataset.state === 'ready'", timeout=30000)
    assert "uploaded lse_arena.yaml" in page.text_content("#status")
    assert "80 × 60 px" in page.text_content("#map-info")
