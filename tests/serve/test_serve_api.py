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

from cprpn.bench.suites import default_maps_dir
from cprpn.cli import main as cli_main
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
    assert set(cli) - {"map"} <= set(svc)
    for key in ("status", "success", "planner", "length_px", "length_m", "path_px", "path_m",
                "start_px", "goal_px", "metrics", "validation", "resolution_m", "origin_m",
                "robot_radius_m"):
        assert svc[key] == cli[key], key
    assert svc["validation"]["ok"] and svc["region"] is None and svc["probability"] is None


@needs_shared
def test_learned_plan_carries_region_and_probability(client):
    r = client.post("/v1/plan", json=TB3)
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["planner"] == "cprpn" and d["success"] and d["validation"]["ok"]
    assert {"inference", "planner", "total"} <= set(d["timings_s"])
    region = np.asarray(Image.open(io.BytesIO(base64.b64decode(d["region"]["png"])))) > 127
    prob = np.asarray(Image.open(io.BytesIO(base64.b64decode(d["probability"]["png"]))))
    assert region.shape == prob.shape == (384, 384)
    assert region.sum() == d["region"]["pixels"] > 0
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
    ({**TB3, "time_limit": 1e6}, 400, "time_limit"),
    ({k: v for k, v in TB3.items() if k != "goal"}, 422, "goal"),
])
def test_bad_plan_requests_are_4xx_with_a_reason(client, body, status, words):
    assert words in error_of(client.post("/v1/plan", json=body), status)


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
