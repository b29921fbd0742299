"""The viewer in a real headless Chromium (Debian's, driven by Playwright; no browser download):
click start and goal on a shared map, see the path drawn, switch planners (a colour key names the
dashed earlier paths), a scale bar in metres, the map zoomed to fill the canvas in the CLI
pictures' colours; a screenshot is saved under out/test-artifacts/ and its path printed."""
from pathlib import Path

import numpy as np
import pytest

sync_api = pytest.importorskip("playwright.sync_api")

from cprpn import viz
from cprpn.bench.suites import default_maps_dir
from cprpn.maps.io import load_map, map_picture

SHARED = default_maps_dir()
pytestmark = pytest.mark.skipif(SHARED is None, reason="shared maps not found")
SCREENSHOT = Path(__file__).resolve().parents[2] / "out" / "test-artifacts" / "viewer.png"
# flags for a root, offline, headless machine: no sandbox, no GPU, no calls home
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
def _rgb(colour) -> tuple[int, ...]:
    if isinstance(colour, str):
        return tuple(int(colour[i:i + 2], 16) for i in (1, 3, 5))
    return tuple(round(255 * c) for c in colour)


PATH_RGB = _rgb(viz.PATH_COLOURS[0])  # the current planner's path: the CLI's first path colour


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


def _canvas_rgb(pg, x: float, y: float) -> np.ndarray:
    """The drawn colour at map pixel (x, y)."""
    return np.asarray(pg.evaluate(f"""(() => {{
        const [cx, cy] = window.cprpnViewer.pixelToCanvas({x}, {y});
        const c = document.getElementById('map-canvas');
        return Array.from(c.getContext('2d').getImageData(Math.floor(cx), Math.floor(cy), 1, 1)
                          .data.slice(0, 3));
    }})()"""))


def _finished(pg, runs: int, timeout_ms: int = 60000) -> str:
    pg.wait_for_function(f"window.cprpnViewer.state.runs >= {runs} && "
                         "['done', 'no-path', 'error'].includes(document.body.dataset.state)",
                         timeout=timeout_ms)
    return pg.evaluate("document.body.dataset.state")


def test_click_start_and_goal_draws_the_path(page, live_server, capsys):
    grid = load_map(SHARED / "ros" / "tb3_sandbox.yaml").inflate(0.1)
    (sx, sy), (gx, gy) = np.floor(grid.world_to_pixel(np.array([[-1.5, -0.5], [1.5, 0.5]])))
    assert grid.free[int(sy), int(sx)] and grid.free[int(gy), int(gx)]
    page.goto(f"{live_server}/?map=ros-tb3_sandbox&planner=cprpn")  # the corridor planner: its layers
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30000)
    assert page.input_value("#map-select") == "ros-tb3_sandbox"
    # the CLI pictures' colours: free light, obstacles dark (cprpn.viz)
    raw = load_map(SHARED / "ros" / "tb3_sandbox.yaml")
    rows, cols = np.nonzero(raw.free)
    assert np.abs(_canvas_rgb(page, cols[0], rows[0]) - _rgb(viz.FREE_RGB)).max() <= 2
    rows, cols = np.nonzero(raw.occupied & ~raw.meta["unknown"])
    assert np.abs(_canvas_rgb(page, cols[0], rows[0]) - _rgb(viz.OBSTACLE_RGB)).max() <= 2
    _click_pixel(page, sx, sy)
    _click_pixel(page, gx, gy)
    assert _finished(page, 1) == "done", page.text_content("#status")
    assert "cprpn: ok" in page.text_content("#status")
    points = int(page.get_attribute("#map-canvas", "data-path-points"))
    assert points >= 2
    # a pixel on the drawn path has the path colour; the timings table lists the stages
    path = page.evaluate("window.cprpnViewer.state.results['cprpn'].path_px")
    mx, my = (np.asarray(path[0]) + np.asarray(path[1])) / 2
    rgb = _canvas_rgb(page, mx, my)
    assert np.abs(rgb - PATH_RGB).max() < 40, rgb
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
    # the colour key: the current planner solid in the path colour, the earlier one dashed
    key = page.locator("#path-key li")
    assert key.count() == 2
    entries = {key.nth(i).get_attribute("data-planner"): key.nth(i) for i in range(2)}
    assert set(entries) == {"cprpn", "astar"}
    astar_line = entries["astar"].locator(".line")
    assert "dashed" in astar_line.get_attribute("class") and "earlier" in entries["astar"].text_content()
    assert "dashed" not in entries["cprpn"].locator(".line").get_attribute("class")
    colour = page.evaluate("getComputedStyle(document.querySelector(\"#path-key li[data-planner='astar'] "
                           ".line\")).borderTopColor")
    assert tuple(int(v) for v in colour[colour.index("(") + 1:-1].split(",")[:3]) == \
        _rgb(viz.PATH_COLOURS[1])
    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOT), full_page=True)
    assert SCREENSHOT.stat().st_size > 10_000
    assert not page.errors, page.errors
    with capsys.disabled():
        print(f"\nviewer screenshot: {SCREENSHOT}")


def test_bad_click_shows_the_reason(page, live_server):
    page.goto(f"{live_server}/?map=ros-tb3_sandbox")
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30000)
    v = page.evaluate("window.cprpnViewer.state.view")  # its corner: the margin round the known part
    _click_pixel(page, v["x"], v["y"])  # unknown space: occupied
    _click_pixel(page, v["x"] + 1, v["y"] + 1)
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


def test_map_fills_the_canvas_with_a_scale_bar(page, live_server):
    """tb3_sandbox is 384 x 384 px, of which the known part is 114 x 105 (8 %): the view zooms
    to it, so it fills the canvas (it filled a twelfth), and a scale bar in metres sits below."""
    raw = load_map(SHARED / "ros" / "tb3_sandbox.yaml")
    rows, cols = np.nonzero(map_picture(raw) != 205)  # known cells
    known_w, known_h = cols.max() - cols.min() + 1, rows.max() - rows.min() + 1
    page.goto(f"{live_server}/?map=ros-tb3_sandbox")
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30000)
    view = page.evaluate("""(() => {
        const c = document.getElementById('map-canvas'), r = c.getBoundingClientRect();
        const v = document.getElementById('view').getBoundingClientRect();
        return {w: c.width, h: c.height, css_w: r.width, view_w: v.width,
                scale: window.cprpnViewer.state.scale};
    })()""")
    scale = view["scale"]
    assert known_w * scale >= 0.85 * view["w"] and known_h * scale >= 0.85 * view["h"], view
    assert known_w * known_h * scale ** 2 >= 0.7 * view["w"] * view["h"], view
    assert view["css_w"] >= 0.5 * view["view_w"], view  # a canvas as large as the page allows
    bar = page.locator("#scale-bar")
    assert bar.is_visible()
    label = bar.locator(".label").text_content()
    metres = float(bar.get_attribute("data-metres"))
    assert label == f"{metres:g} m" and metres > 0
    bar_px = float(bar.get_attribute("data-bar-px"))
    assert bar_px == pytest.approx(metres / raw.resolution * scale * view["css_w"] / view["w"], rel=1e-3)
    assert 0.05 * view["css_w"] < bar_px <= 0.2 * view["css_w"] + 1
    assert page.evaluate("document.querySelector('#scale-bar .bar').getBoundingClientRect().width") \
        == pytest.approx(bar_px, abs=1)
    # the whole map on request
    page.uncheck("#fit-known")
    assert page.evaluate("window.cprpnViewer.state.view.w") == raw.width
    page.check("#fit-known")
    assert page.evaluate("window.cprpnViewer.state.view.w") < raw.width / 2
    assert not page.errors, page.errors


def test_a_car_plan_draws_its_footprints(page, live_server):
    """Robot "car": the kinematic options show, the planner becomes the kinematic default, the
    poses' footprints are drawn along the path, and the answer passes the kinematic checker."""
    from cprpn.kinematics.robot import robot_from_options
    from cprpn.kinematics.validate import validate_kinematic_path

    grid = load_map(SHARED / "ros" / "tb3_sandbox.yaml")
    (sx, sy), (gx, gy) = np.floor(grid.world_to_pixel(np.array([[-1.5, -0.5], [1.5, 0.5]])))
    page.goto(f"{live_server}/?map=ros-tb3_sandbox")
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30000)
    runs = page.evaluate("window.cprpnViewer.state.runs")
    page.select_option("#robot-select", "car")
    assert page.is_visible("#kinematic-options")
    kinematic = page.evaluate("window.cprpnViewer.state.kinematicPlanners")
    planner = page.input_value("#planner-select")
    assert planner in kinematic and "hybrid-astar" in kinematic
    page.fill("#turning-radius", "0.3")
    page.fill("#footprint-l", "0.3")
    page.fill("#footprint-w", "0.2")
    _click_pixel(page, sx, sy)
    _click_pixel(page, gx, gy)
    assert _finished(page, runs + 1) == "done", page.text_content("#status")
    report = page.evaluate(f"window.cprpnViewer.state.results['{planner}']")
    assert report["robot"]["model"] == "car" and len(report["poses_px"]) >= 2
    assert int(page.get_attribute("#map-canvas", "data-footprints")) >= 2
    robot = robot_from_options("car", 0.3, (0.3, 0.2))
    poses = np.asarray(report["poses_px"], float)
    assert validate_kinematic_path(grid.free, grid.resolution, robot, poses, (sx, sy, 0.0), (gx, gy, 0.0)).ok
    assert not page.errors, page.errors


def test_a_car_is_offered_car_planners_and_only_the_latest_answer_speaks(page, live_server):
    """With a car, the planner list offers the kinematic planners only (a point robot: the
    others); picking another planner while one is still planning leaves the status line and the
    drawn path to the planner now selected, whichever answer arrives last."""
    grid = load_map(SHARED / "ros" / "tb3_sandbox.yaml")
    (sx, sy), (gx, gy) = np.floor(grid.world_to_pixel(np.array([[-1.5, -0.5], [1.5, 0.5]])))
    page.goto(f"{live_server}/?map=ros-tb3_sandbox")
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30000)
    offered = "Array.from(document.querySelectorAll('#planner-select option')).filter(o => !o.disabled).map(o => o.value)"
    kinematic = set(page.evaluate("window.cprpnViewer.state.kinematicPlanners"))
    assert not set(page.evaluate(offered)) & kinematic  # a point robot: no car planner offered
    page.select_option("#robot-select", "car")
    assert set(page.evaluate(offered)) == kinematic
    page.fill("#turning-radius", "0.3")
    page.fill("#footprint-l", "0.3")
    page.fill("#footprint-w", "0.2")
    runs = page.evaluate("window.cprpnViewer.state.runs")
    _click_pixel(page, sx, sy)
    _click_pixel(page, gx, gy)  # plans with the kinematic default ...
    page.select_option("#planner-select", "hybrid-astar")  # ... and at once with hybrid-astar
    page.wait_for_function("document.body.dataset.state === 'done' && "
                           "window.cprpnViewer.state.results['hybrid-astar'] !== undefined", timeout=60000)
    page.wait_for_timeout(3000)  # room for the superseded answer to arrive, and be ignored
    assert page.text_content("#status").startswith("hybrid-astar: ok")
    assert page.evaluate("window.cprpnViewer.state.runs") >= runs + 1
    page.select_option("#robot-select", "holonomic")
    assert page.input_value("#planner-select") not in kinematic
    assert not page.errors, page.errors
