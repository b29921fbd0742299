"""Cost-aware planning over HTTP means what ``cprpn plan --costmap FILE --cost-penalty W``
means: a costmap is uploaded for a stored map (as maps are, by id), ``POST /v1/plan`` names it
with ``costmap_id`` and weighs it with ``cost_penalty``; the answer reports the path's
cost-weighted length and clearance; a bad field is 422, a bad file 400, an unknown id 404."""
import io

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx2")

from fastapi.testclient import TestClient
from scipy.ndimage import distance_transform_edt

from cprpn.planning.smooth import densify
from cprpn.planning.validate import validate_path
from cprpn.serve import Limits, create_app

H, W = 60, 100
QUERIES = [([5, 30], [94, 30]), ([5, 8], [94, 52]), ([10, 52], [90, 8])]


def _room() -> tuple[np.ndarray, np.ndarray]:
    """(occupancy, Nav2 costmap values) of a walled room with a block in the middle."""
    occ = np.zeros((H, W), dtype=bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    occ[16:44, 44:56] = True
    d = distance_transform_edt(~occ)
    values = np.where(d <= 2, 99, np.where(d < 12, np.rint(98 * np.exp(-0.3 * (d - 2))), 0))
    values[occ] = 100
    return occ, values.astype(np.int8)


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


@pytest.fixture(scope="module")
def ids(tmp_path_factory):
    occ, values = _room()
    store = tmp_path_factory.mktemp("store")
    with TestClient(create_app(Limits(workers=1), maps_dir=None, store_dir=store)) as c:
        r = c.post("/v1/maps", files=[("files", ("room.npy", _npy(occ)))])
        assert r.status_code == 201, r.text
        map_id = r.json()["id"]
        r = c.post("/v1/costmaps", data={"map_id": map_id}, files=[("files", ("room-costmap.npy", _npy(values)))])
        assert r.status_code == 201, r.text
        info = r.json()
        assert info["map_id"] == map_id and (info["width"], info["height"]) == (W, H)
        assert info["lethal_px"] == int(occ.sum()) and info["id"].startswith("c-")
        yield c, map_id, info["id"], store


def _plan(c, map_id, costmap_id, start, goal, **extra):
    return c.post("/v1/plan", json={"map_id": map_id, "costmap_id": costmap_id, "start": start,
                                    "goal": goal, "planner": "astar", "layers": False, **extra})


def test_cost_aware_paths_keep_clear_and_never_enter_lethal_or_inscribed(ids):
    c, map_id, cid, _ = ids
    _, values = _room()
    medians = {}
    for penalty in (0.0, 3.0):
        got = []
        for start, goal in QUERIES:
            r = _plan(c, map_id, cid, start, goal, cost_penalty=penalty)
            assert r.status_code == 200, r.text
            rep = r.json()
            assert rep["status"] == "ok" and rep["validation"]["ok"]
            path = np.asarray(rep["path_px"])
            assert validate_path(values < 99, path, start, goal).ok
            cells = np.rint(densify(path, 0.5)).astype(int)
            assert (values[cells[:, 1], cells[:, 0]] < 99).all()
            cm = rep["costmap"]
            assert cm["id"] == cid and cm["cost_penalty"] == penalty
            assert cm["cost_length_px"] == pytest.approx(rep["length_px"] + penalty * cm["cell_cost_px"])
            assert cm["clearance_min_m"] == pytest.approx(cm["clearance_min_px"] * 0.05)
            assert rep["robot_radius_m"] == 0.0  # not inflated again: the inscribed cells are the radius
            got.append(cm["clearance_median_px"])
        medians[penalty] = float(np.median(got))
    assert medians[3.0] > medians[0.0], medians
    # what `cprpn plan --costmap` answers, too
    r = _plan(c, map_id, cid, *QUERIES[0], cost_penalty=3.0, planner="cprpn")
    assert r.status_code == 200 and r.json()["status"] == "ok", r.text
    assert r.json()["rung"] in (0, 1, 3)


def test_another_process_on_the_store_finds_the_costmap(ids):
    _, map_id, cid, store = ids
    with TestClient(create_app(Limits(workers=1), maps_dir=None, store_dir=store)) as other:
        r = _plan(other, map_id, cid, *QUERIES[0], cost_penalty=3.0)
        assert r.status_code == 200 and r.json()["costmap"]["id"] == cid, r.text


@pytest.mark.parametrize("extra, status, words", [
    ({"cost_penalty": -1.0}, 422, "cost_penalty must be a number >= 0"),
    ({"cost_penalty": True}, 422, "cost_penalty must be a number >= 0"),
    ({"cost_penalty": "2"}, 422, "cost_penalty must be a number >= 0"),
    ({"cost_penalty": 2.0, "planner": "anyangle"}, 422, "cost_penalty applies to the planners cprpn, auto, cprpn-rrtstar, astar"),
    ({"cost_penalty": 2.0, "costmap_id": None}, 422, "give costmap_id"),
    ({"cost_penalty": 2.0, "heuristic_weight": 2.0}, 422, "heuristic_weight would not apply"),
    ({"costmap_id": "c-" + "0" * 64}, 404, "no costmap with id"),
    ({"start": [1, 30]}, 422, "obstacle"),  # a lethal cell
    ({"start": [2, 30]}, 422, "obstacle"),  # an inscribed one
])
def test_bad_costmap_requests_are_4xx_naming_the_field(ids, extra, status, words):
    c, map_id, cid, _ = ids
    body = {"map_id": map_id, "costmap_id": cid, "start": [5, 30], "goal": [94, 30], "planner": "astar",
            "layers": False, **extra}
    r = c.post("/v1/plan", json=body)
    assert r.status_code == status, r.text
    assert words in r.json()["error"], r.text


def test_a_costmap_of_another_map_is_422(ids):
    c, map_id, cid, _ = ids
    occ, _ = _room()
    occ[5, 5] = True  # another map of the same size
    other = c.post("/v1/maps", files=[("files", ("other.npy", _npy(occ)))]).json()["id"]
    r = _plan(c, other, cid, *QUERIES[0])
    assert r.status_code == 422 and "was uploaded for map" in r.json()["error"], r.text


@pytest.mark.parametrize("files, status, words", [
    ([("files", ("c.npy", b"not a numpy file"))], 400, "unreadable"),
    ([("files", ("c.npy", _npy(np.zeros((5, 5), np.int8))))], 400, "has shape (5, 5)"),
    ([("files", ("c.npy", _npy(np.full((H, W), 0.5))))], 400, "expected integer values"),
    ([("files", ("c.npy", _npy(np.full((H, W), 120, np.int16))))], 400, "outside -1..100"),
    ([("files", ("c.png", b"\x89PNG"))], 400, "upload one costmap .npy"),
])
def test_bad_costmap_files_are_400(ids, files, status, words):
    c, map_id, _, _ = ids
    r = c.post("/v1/costmaps", data={"map_id": map_id}, files=files)
    assert r.status_code == status, r.text
    assert words in r.json()["error"], r.text
    r = c.post("/v1/costmaps", data={"map_id": "u-nope"}, files=files)
    assert r.status_code == 404


def test_a_map_saver_raw_costmap_is_the_same_costmap(ids):
    """map_saver_cli --mode raw's .yaml + image (pixel = value, above 100 unknown) is read as the
    .npy of the same values: the same content, the same id."""
    from PIL import Image

    c, map_id, cid, _ = ids
    _, values = _room()
    buf = io.BytesIO()
    Image.fromarray(values.astype(np.uint8)).save(buf, format="PNG")
    yaml = b"image: room-costmap.png\nmode: raw\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
    r = c.post("/v1/costmaps", data={"map_id": map_id},
               files=[("files", ("room-costmap.yaml", yaml)), ("files", ("room-costmap.png", buf.getvalue()))])
    assert r.status_code == 201, r.text
    assert r.json()["id"] == cid
