"""The HTTP API in-process: maps, uploads, plans, limits, and every error as a 4xx JSON body."""
import base64
import io
import json
import threading
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx2")  # what starlette's TestClient uses

from fastapi.testclient import TestClient
from PIL import Image

from cprpn import viz
from cprpn.bench.suites import default_maps_dir
from cprpn.cli import main as cli_main
from cprpn.maps.io import load_map
from cprpn.serve import Limits, create_app

SHARED = default_maps_dir()
needs_shared = pytest.mark.skipif(SHARED is None, reason="shared maps not found")
TB3 = {"map_id": "ros-tb3_sandbox", "start": [-1.5, -0.5], "goal": [1.5, 0.5], "units": "m"}
WALLED_MAP = b"type octile\nheight 5\nwidth 9\nmap\n....@....\n....@....\n....@....\n....@....\n....@....\n"


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(Limits(workers=2, request_timeout_s=60.0))) as c:
        yield c


def error_of(resp, status: int) -> str:
    assert resp.status_code == status, resp.text
    body = resp.json()
    assert set(body) == {"error"} and isinstance(body["error"], str) and body["error"]
    return body["error"]


def upload(client, *files):
    return client.post("/v1/maps", files=[("files", (name, data)) for name, data in files])


def test_health_planners_and_openapi(client):
    h = client.get("/healthz").json()
    assert h["status"] == "ok" and h["workers"] == 2 and h["in_progress"] == 0
    p = client.get("/v1/planners").json()
    assert "cprpn" in p["planners"] and "astar" in p["planners"] and p["default"] in p["planners"]
    spec = client.get("/openapi.json").json()
    assert {"/healthz", "/v1/maps", "/v1/plan", "/v1/maps/{map_id}/image.png"} <= set(spec["paths"])


def test_viewer_is_served_without_outside_assets(client):
    page = client.get("/")
    assert page.status_code == 200 and "/web/viewer.js" in page.text
    for name in ("viewer.js", "viewer.css"):
        r = client.get(f"/web/{name}")
        assert r.status_code == 200 and len(r.text) > 500
    for text in (page.text, client.get("/web/viewer.js").text, client.get("/web/viewer.css").text):
        assert "http://" not in text and "https://" not in text and "//cdn" not in text


@needs_shared
def test_shared_maps_are_listed_with_images(client):
    maps = {m["id"]: m for m in client.get("/v1/maps").json()["maps"]}
    tb3 = maps["ros-tb3_sandbox"]
    assert (tb3["width"], tb3["height"], tb3["source"]) == (384, 384, "shared")
    assert tb3["origin_m"] == [-10.0, -10.0]
    img = client.get("/v1/maps/ros-tb3_sandbox/image.png")
    assert img.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(img.content)).size == (384, 384)


@needs_shared
def test_plan_json_is_what_cprpn_plan_out_writes(client, tmp_path):
    """Same map, query and planner: the service's JSON holds the CLI's --out record."""
    out = tmp_path / "plan.json"
    rc = cli_main(["plan", "--map", str(SHARED / "ros" / "tb3_sandbox.yaml"), "--units", "m",
                   "--start=-1.5,-0.5", "--goal", "1.5,0.5", "--planner", "astar",
                   "--out", str(out)])
    assert rc == 0
    cli = json.loads(out.read_text())
    r = client.post("/v1/plan", json={**TB3, "planner": "astar"})
    assert r.status_code == 200, r.text
    svc = r.json()
    assert set(cli) - {"map", "load_s"} <= set(svc)  # load_s: the CLI process's one-time loading
    for key in ("status", "success", "planner", "length_px", "length_m", "path_px", "path_m",
                "start_px", "goal_px", "metrics", "validation", "resolution_m", "origin_m",
                "robot_radius_m"):
        assert svc[key] == cli[key], key
    assert svc["validation"]["ok"] and svc["region"] is None and svc["probability"] is None


@needs_shared
def test_learned_plan_carries_region_and_probability(client):
    r = client.post("/v1/plan", json={**TB3, "planner": "cprpn"})
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["planner"] == "cprpn" and d["success"] and d["validation"]["ok"]
    assert {"inference", "planner", "total"} <= set(d["timings_s"])
    region = np.asarray(Image.open(io.BytesIO(base64.b64decode(d["region"]["png"])))) > 127
    prob = np.asarray(Image.open(io.BytesIO(base64.b64decode(d["probability"]["png"]))))
    assert region.shape == prob.shape == (384, 384)
    # one region size: the picture is the region searched (free cells), region_px counts it
    # (it used to be 1104 px in the picture's "pixels", obstacle cells included, vs region_px 1061)
    assert set(d["region"]) == {"png"}
    assert region.sum() == d["region_px"] > 0
    free = load_map(SHARED / "ros" / "tb3_sandbox.yaml").inflate(d["robot_radius_m"]).free
    assert not (region & ~free).any()
    assert prob[region].mean() > prob[~region].mean()  # the region is the likely corridor
    # the path's start and goal are the metre points given
    assert np.allclose(d["path_m"][0], TB3["start"]) and np.allclose(d["path_m"][-1], TB3["goal"])


@needs_shared
def test_upload_ros_yaml_with_its_image_then_plan(client):
    yaml_text = (SHARED / "ros" / "lse_arena.yaml").read_bytes()
    pgm = (SHARED / "ros" / "lse_arena.pgm").read_bytes()
    r = upload(client, ("arena.yaml", yaml_text), ("whatever-name.pgm", pgm))
    assert r.status_code == 201, r.text
    info = r.json()
    assert info["id"].startswith("u-") and (info["width"], info["height"]) == (80, 60)
    assert info["id"] in {m["id"] for m in client.get("/v1/maps").json()["maps"]}
    plan = client.post("/v1/plan", json={"map_id": info["id"], "start": [10, 10],
                                         "goal": [60, 45], "planner": "anyangle"})
    assert plan.status_code == 200 and plan.json()["status"] in ("ok", "no_path"), plan.text


def test_upload_movingai_and_png_maps(client):
    r = upload(client, ("walled.map", WALLED_MAP))
    assert r.status_code == 201, r.text
    # disconnected halves: 200 with status no_path (a proven answer, not an error)
    plan = client.post("/v1/plan", json={"map_id": r.json()["id"], "start": [1, 2],
                                         "goal": [7, 2], "planner": "astar", "robot_radius_m": 0})
    assert plan.status_code == 200 and plan.json()["status"] == "no_path", plan.text
    buf = io.BytesIO()
    Image.fromarray(np.full((40, 50), 254, np.uint8)).save(buf, format="PNG")
    r = upload(client, ("free.png", buf.getvalue()))
    assert r.status_code == 201 and (r.json()["width"], r.json()["height"]) == (50, 40)
    plan = client.post("/v1/plan", json={"map_id": r.json()["id"], "start": [5, 5],
                                         "goal": [45, 35], "planner": "cprpn"})
    assert plan.status_code == 200 and plan.json()["success"], plan.text


@pytest.mark.parametrize("files, words", [
    ([("m.yaml", b"image: ../../etc/hostname\nresolution: 0.05\norigin: [0, 0, 0]\n"),
      ("x.pgm", b"P5 1 1 255\n\x00")], "without folders"),
    ([("m.yaml", b"image: /etc/hostname\nresolution: 0.05\norigin: [0, 0, 0]\n"),
      ("x.pgm", b"P5 1 1 255\n\x00")], "without folders"),
    ([("m.yaml", b": not yaml : ["), ("x.pgm", b"")], "YAML"),
    ([("m.yaml", b"image: x.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")], "plus the one image"),
    ([("broken.png", b"not a png")], "unreadable image"),
    ([("notes.txt", b"hello")], "unsupported"),
    ([("a.map", b"type octile\nheight 2\nwidth 2\nmap\n..\n")], "height"),
    ([("a.png", b"x"), ("b.png", b"y")], "upload one map file"),
    # a rotated origin: the loader's one rule (maps.io.check_origin_yaw), as the ROS node's
    ([("m.yaml", b"image: x.pgm\nresolution: 0.05\norigin: [0, 0, 0.3]\n"),
      ("x.pgm", b"P5 2 2 255\n\xfe\xfe\xfe\xfe")], "the map origin is rotated (yaw 0.3 rad)"),
])
def test_bad_uploads_are_400_with_a_reason(client, files, words):
    assert words in error_of(upload(client, *files), 400)


def test_missing_files_field_is_422(client):
    error_of(client.post("/v1/maps", data={"x": "1"}), 422)


def test_size_limits_are_413():
    with TestClient(create_app(Limits(max_upload_bytes=2000, max_map_pixels=100), maps_dir=None)) as c:
        assert "over the limit" in error_of(upload(c, ("big.map", b"." * 5000)), 413)
        buf = io.BytesIO()
        Image.fromarray(np.zeros((20, 20), np.uint8)).save(buf, format="PNG")
        assert "pixels" in error_of(upload(c, ("many.png", buf.getvalue())), 413)
        small = b"type octile\nheight 20\nwidth 20\nmap\n" + b"....................\n" * 20
        assert "pixels" in error_of(upload(c, ("many.map", small)), 413)


@needs_shared
@pytest.mark.parametrize("body, status, words", [
    ({**TB3, "map_id": "nope"}, 404, "no map"),
    ({**TB3, "start": [100.0, 0.0]}, 422, "outside"),
    ({**TB3, "units": "px", "start": [0, 0]}, 422, "obstacle"),
    ({**TB3, "planner": "dijkstra9"}, 422, "planner"),
    ({**TB3, "robot_radius_m": -1}, 422, "robot_radius_m"),
    ({**TB3, "start": [1.0]}, 422, "start"),
    ({**TB3, "bogus": 1}, 422, "bogus"),
    ({**TB3, "time_limit": 0}, 422, "time_limit"),
    ({**TB3, "time_limit": 1e6}, 422, "time_limit"),   # beyond the request timeout: a bad field
    ({**TB3, "time_limit": 1e9}, 422, "request timeout"),
    ({**TB3, "time_limit": True}, 422, "time_limit"),
    ({k: v for k, v in TB3.items() if k != "goal"}, 422, "goal"),
    # strict types: a JSON number is a coordinate (3 as well as 3.0), true and "3" are not
    ({**TB3, "start": [True, False]}, 422, "start.0: Input should be a valid number"),
    ({**TB3, "start": ["-1.5", "-0.5"]}, 422, "start.0: Input should be a valid number"),
    ({**TB3, "goal": [1, None]}, 422, "goal.1: Input should be a valid number"),
    ({**TB3, "map_id": 5}, 422, "map_id"),
    ({**TB3, "layers": 1}, 422, "layers"),
    ({**TB3, "dense": "yes"}, 422, "dense"),
    # the robot radius and the threshold through the CLI's checks: same bound, same words
    ({**TB3, "robot_radius_m": 11}, 422, "robot_radius_m must be a number of metres in [0, 10]"),
    ({**TB3, "robot_radius_m": True}, 422, "robot_radius_m must be a number of metres"),
    ({**TB3, "robot_radius_m": "0.1"}, 422, "robot_radius_m must be a number of metres"),
    ({**TB3, "threshold": 1.5}, 422, "threshold must be a number in [0, 1]"),
    ({**TB3, "threshold": "0.5"}, 422, "threshold must be a number in [0, 1]"),
    ({**TB3, "threshold": True}, 422, "threshold must be a number in [0, 1]"),
    ({**TB3, "threshold": 0.5, "planner": "astar"}, 422, "cprpn-rs-rrtstar only"),
    ({**TB3, "threshold_range": [0.2, 0.6], "planner": "region"}, 422, "cprpn-rs-rrtstar only"),
    ({**TB3, "threshold_range": [0.6, 0.2]}, 422, "lo <= hi"),
    ({**TB3, "threshold_range": [0.0, 0.5]}, 422, "threshold_range low"),
    ({**TB3, "threshold_range": 0.5}, 422, "two numbers"),
    ({**TB3, "threshold": 0.3, "threshold_range": [0.2, 0.6]}, 422, "not both"),
])
def test_bad_plan_requests_are_4xx_with_a_reason(client, body, status, words):
    assert words in error_of(client.post("/v1/plan", json=body), status)


def test_truncated_multipart_upload_says_so(client):
    """A body cut before its closing boundary (a client or proxy that gave up): 400 naming the
    truncation, not "files: Field required" for the file the client did send."""
    head = (b'--XyZ\r\nContent-Disposition: form-data; name="files"; filename="w.map"\r\n'
            b"Content-Type: application/octet-stream\r\n\r\n")
    whole = head + WALLED_MAP + b"\r\n--XyZ--\r\n"
    kind = {"content-type": "multipart/form-data; boundary=XyZ"}
    assert client.post("/v1/maps", content=whole, headers=kind).status_code == 201
    for cut in (len(head) + 20, len(whole) - 9, 12):
        assert "truncated multipart" in error_of(client.post("/v1/maps", content=whole[:cut],
                                                             headers=kind), 400)


def test_chunked_body_over_the_limit_is_413():
    """Without a Content-Length the limit is counted chunk by chunk: still a 413 with the reason."""
    with TestClient(create_app(Limits(max_upload_bytes=2000), maps_dir=None)) as c:
        def chunks():
            yield b'--B\r\nContent-Disposition: form-data; name="files"; filename="a.map"\r\n\r\n'
            for _ in range(10):
                yield b"." * 500
        r = c.post("/v1/maps", content=chunks(), headers={"content-type": "multipart/form-data; boundary=B"})
        assert "over the limit" in error_of(r, 413)


@needs_shared
def test_threshold_and_threshold_range_for_the_learned_planner(client):
    """HTTP sets the region rule as `cprpn plan --threshold` / `--threshold-range` do."""
    fixed = client.post("/v1/plan", json={**TB3, "planner": "cprpn", "threshold": 0.3})
    assert fixed.status_code == 200, fixed.text
    assert fixed.json()["success"] and fixed.json()["info"]["threshold"] == pytest.approx(0.3)
    assert fixed.json()["info"]["region_rule"] == {"kind": "fixed", "cutoff": 0.3}
    ranged = client.post("/v1/plan", json={**TB3, "planner": "cprpn", "threshold_range": [0.2, 0.6]})
    assert ranged.status_code == 200, ranged.text
    assert ranged.json()["info"]["region_rule"] == {"kind": "connecting", "lo": 0.2, "hi": 0.6}
    assert 0.2 <= ranged.json()["info"]["threshold"] <= 0.6
    # a planner per value would load the network per value: they share the cached one
    svc = client.app.state.service
    assert svc.planner_for(svc_request(threshold=0.4)).predictor is \
        svc.planner_for(svc_request()).predictor


def svc_request(**kw):
    from cprpn.serve.app import PlanRequest
    return PlanRequest(**{**TB3, "planner": "cprpn", **kw})


@needs_shared
def test_dense_path_is_one_call_away(client):
    """The JSON path stays the planner's (sparse); dense: true adds it a point per cell, as the
    ROS node answers, on the same curve."""
    sparse = client.post("/v1/plan", json={**TB3, "planner": "anyangle"}).json()
    assert "path_dense_px" not in sparse
    r = client.post("/v1/plan", json={**TB3, "planner": "anyangle", "dense": True, "layers": False})
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["path_px"] == sparse["path_px"]
    dense, dense_m = np.asarray(d["path_dense_px"]), np.asarray(d["path_dense_m"])
    assert len(dense) > 2 * len(d["path_px"]) and dense.shape == dense_m.shape
    assert np.hypot(*np.diff(dense, axis=0).T).max() <= 1.0 + 1e-9
    assert np.allclose(dense[[0, -1]], np.asarray(d["path_px"])[[0, -1]])
    assert np.allclose(dense_m[[0, -1]], np.asarray(d["path_m"])[[0, -1]])
    assert np.hypot(*np.diff(dense_m, axis=0).T).sum() == pytest.approx(d["length_m"])


def test_viewer_style_is_the_cli_pictures_colours(client):
    c = client.get("/v1/style").json()["colours"]
    assert c["paths"] == list(viz.PATH_COLOURS)
    assert c["start"] == viz.START_RGB and c["goal"] == viz.GOAL_RGB
    assert c["free"] == "#%02x%02x%02x" % tuple(round(255 * v) for v in viz.FREE_RGB)
    assert c["obstacle"] == "#%02x%02x%02x" % tuple(round(255 * v) for v in viz.OBSTACLE_RGB)
    assert c["probability_alpha"] == viz.PROB_ALPHA and c["region_alpha"] == viz.REGION_ALPHA


def test_malformed_json_and_unknown_routes(client):
    error_of(client.post("/v1/plan", content=b"{not json", headers={"content-type": "application/json"}), 422)
    error_of(client.get("/v1/nothing"), 404)
    error_of(client.get("/v1/maps/nope/image.png"), 404)
    error_of(client.delete("/v1/plan"), 405)


def test_full_service_answers_503_with_retry_after():
    app = create_app(Limits(workers=1, max_pending=2), maps_dir=None)
    gate = app.state.service.gate
    with TestClient(app) as c:
        map_id = upload(c, ("walled.map", WALLED_MAP)).json()["id"]
        assert gate.try_acquire() and gate.try_acquire()  # two requests "in progress"
        try:
            r = c.post("/v1/plan", json={"map_id": map_id, "start": [1, 2], "goal": [2, 2]})
            assert "busy" in error_of(r, 503)
            assert r.headers["retry-after"] == "1"
            assert c.get("/healthz").status_code == 200  # still answers while full
        finally:
            gate.release()
            gate.release()
        assert c.post("/v1/plan", json={"map_id": map_id, "start": [1, 2], "goal": [2, 2],
                                        "planner": "astar"}).status_code == 200


def test_slow_request_is_503_and_keeps_its_worker_until_done():
    app = create_app(Limits(workers=1, request_timeout_s=0.2), maps_dir=None)
    svc = app.state.service
    done = threading.Event()
    real = svc.plan_job

    def slow(req):
        time.sleep(0.6)
        done.set()
        return real(req)

    svc.plan_job = slow
    with TestClient(app) as c:
        map_id = upload(c, ("walled.map", WALLED_MAP)).json()["id"]
        r = c.post("/v1/plan", json={"map_id": map_id, "start": [1, 2], "goal": [2, 2]})
        assert "did not finish" in error_of(r, 503) and "retry-after" in r.headers
        assert c.get("/healthz").json()["in_progress"] == 1  # the work is still counted
        assert done.wait(5)
        deadline = time.monotonic() + 5
        while c.get("/healthz").json()["in_progress"] and time.monotonic() < deadline:
            time.sleep(0.02)
        assert c.get("/healthz").json()["in_progress"] == 0


@needs_shared
def test_time_limit_is_the_planners_stop_condition(client):
    """RRT* improves its path until the stop condition fires: time_limit bounds it."""
    body = {"map_id": "ros-lse_arena", "start": [10, 10], "goal": [60, 45], "planner": "rrtstar",
            "robot_radius_m": 0.05}
    t0 = time.perf_counter()
    r = client.post("/v1/plan", json={**body, "time_limit": 0.3})
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["status"] == "ok" and d["validation"]["ok"]
    assert 0.25 < d["timings_s"]["total"] < 1.5 and time.perf_counter() - t0 < 10


CAR = {"robot": "car", "turning_radius_m": 0.3, "footprint_m": [0.3, 0.2]}


@needs_shared
def test_a_car_plan_returns_poses_the_kinematic_checker_accepts(client):
    """POST /v1/plan with a car robot and headings: poses_px / poses_m with the body heading and
    direction, the kinematic validator's verdict, the robot echoed (issue 20, target 4)."""
    from cprpn.kinematics.robot import Footprint, Robot
    from cprpn.kinematics.validate import validate_kinematic_path

    body = {**TB3, "start": [-1.5, -0.5, 0.0], "goal": [1.5, 0.5, 1.5707963], "planner": "hybrid-astar",
            "time_limit": 20.0, **CAR}
    r = client.post("/v1/plan", json=body)
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["status"] == "ok" and d["validation"]["ok"] and d["robot"]["model"] == "car"
    poses = np.array(d["poses_px"])
    raw = load_map(SHARED / "ros" / "tb3_sandbox.yaml")
    robot = Robot("car", 0.3, Footprint.rectangle(0.3, 0.2))
    assert validate_kinematic_path(raw.free, raw.resolution, robot, poses, d["start_px"], d["goal_px"]).ok
    assert np.array(d["poses_m"])[0, :3] == pytest.approx([-1.5, -0.5, 0.0], abs=1e-6)


@needs_shared
@pytest.mark.parametrize("body, words", [
    ({**TB3, "start": [-1.5, -0.5, 0.0]}, "a start heading needs robot car or dubins"),
    ({**TB3, "footprint_m": [0.3, 0.2]}, "footprint_m applies to a car or dubins robot"),
    ({**TB3, **CAR, "planner": "hybrid-astar"}, "needs start as (x, y, theta)"),
    ({**TB3, **CAR, "start": [-1.5, -0.5, 0.0], "goal": [1.5, 0.5, 0.0], "planner": "astar"},
     "needs hybrid-astar or cprpn-hybrid"),
    ({**TB3, "planner": "hybrid-astar"}, "plans for a car or dubins robot"),
    ({**TB3, **CAR, "footprint_m": [0.3, -0.2], "start": [-1.5, -0.5, 0.0], "goal": [1.5, 0.5, 0.0],
      "planner": "hybrid-astar"}, "footprint width"),
    ({**TB3, "start": [1.0, 2.0, 3.0, 4.0]}, "start"),
])
def test_bad_car_requests_are_422_naming_the_field(client, body, words):
    assert words in error_of(client.post("/v1/plan", json=body), 422)
