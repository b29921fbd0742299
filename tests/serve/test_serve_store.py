"""The persistent map store (issue 22, item 1): content-addressed ids (the same map twice, or
after a restart, has one id), maps served by a restarted service and by a second instance on the
same folder, a corrupt file reported and skipped (never served, never a crash), least recently
used eviction to a size cap, and DELETE gone from every instance."""
import io
import logging
import os
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx2")

from fastapi.testclient import TestClient
from PIL import Image

from cprpn.maps.grid import OccupancyGrid
from cprpn.serve import Limits, create_app
from cprpn.serve.mapdir import MapDirectory, map_id


def _png(seed: int, shape=(40, 50)) -> bytes:
    rng = np.random.default_rng(seed)
    img = np.where(rng.random(shape) < 0.05, 0, 254).astype(np.uint8)
    img[:4, :4] = img[32:39, 42:49] = 254  # room for the start (1, 1) and the goal (45, 35)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def _app(store, **kw):
    return TestClient(create_app(Limits(workers=1), maps_dir=None, store_dir=store, **kw))


def _upload(c, name, data):
    r = c.post("/v1/maps", files=[("files", (name, data))])
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_ids_are_content_addresses():
    occ = np.zeros((4, 5), bool)
    occ[1, 2] = True
    a = OccupancyGrid(occ, 0.05, (1.0, 2.0))
    assert map_id(a) == map_id(OccupancyGrid(occ.copy(), 0.05 + 1e-12, (1.0, 2.0), {"other": "meta"}))
    flipped = occ.copy()
    flipped[0, 0] = True
    others = [OccupancyGrid(flipped, 0.05, (1.0, 2.0)), OccupancyGrid(occ, 0.1, (1.0, 2.0)),
              OccupancyGrid(occ, 0.05, (1.0, 2.5)), OccupancyGrid(occ.reshape(5, 4), 0.05, (1.0, 2.0))]
    assert len({map_id(a), *map(map_id, others)}) == 5
    assert map_id(a).startswith("u-") and len(map_id(a)) == 66


def test_uploads_survive_a_restart_and_are_shared_with_a_second_instance(tmp_path):
    store = tmp_path / "store"
    with _app(store) as c:
        mid = _upload(c, "a.png", _png(0))
        assert _upload(c, "again.png", _png(0)) == mid  # the same map: the same id, one file
        other = _upload(c, "b.png", _png(1))
    assert sorted(p.stem for p in store.glob("*.npz")) == sorted([mid, other])
    with _app(store) as restarted, _app(store) as second:
        for c in (restarted, second):
            assert {mid, other} <= {m["id"] for m in c.get("/v1/maps").json()["maps"]}
            r = c.post("/v1/plan", json={"map_id": mid, "start": [1, 1], "goal": [45, 35], "planner": "astar",
                                         "robot_radius_m": 0})
            assert r.status_code == 200, r.text
        # deleted through one instance: gone from the other too (which had it cached)
        assert second.delete(f"/v1/maps/{mid}").status_code == 204
        assert restarted.get(f"/v1/maps/{mid}").status_code == 404
        assert mid not in {m["id"] for m in restarted.get("/v1/maps").json()["maps"]}
        assert restarted.delete(f"/v1/maps/{mid}").status_code == 404
        assert restarted.get(f"/v1/maps/{other}").status_code == 200


def test_a_corrupt_file_is_reported_and_never_served(tmp_path, caplog):
    store = tmp_path / "store"
    with _app(store) as c:
        good, bad = _upload(c, "good.png", _png(2)), _upload(c, "bad.png", _png(3))
    (store / f"{bad}.npz").write_bytes(b"not a map at all")
    raw = bytearray((store / f"{good}.npz").read_bytes())
    with caplog.at_level(logging.WARNING, logger="cprpn.serve.mapdir"), _app(store) as c:
        assert c.get(f"/v1/maps/{bad}").status_code == 404
        assert bad not in {m["id"] for m in c.get("/v1/maps").json()["maps"]}
        assert c.get(f"/v1/maps/{good}").status_code == 200
    assert any(bad in r.getMessage() and "corrupt" in r.getMessage() for r in caplog.records)
    # a file whose content no longer hashes to its name (bits flipped inside a valid archive)
    d = MapDirectory(store)
    grid, name = d.get(good)
    tampered = OccupancyGrid(~grid.occupied, grid.resolution, grid.origin)
    mid = d.put(tampered, "t")
    (store / f"{good}.npz").write_bytes((store / f"{mid}.npz").read_bytes())
    assert d.get(good) is None and bytes(raw) != (store / f"{good}.npz").read_bytes()


def test_least_recently_used_uploads_are_evicted_beyond_the_cap(tmp_path):
    d = MapDirectory(tmp_path / "s", max_bytes=10 ** 9)
    ids = [d.put(OccupancyGrid(np.random.default_rng(k).random((200, 200)) < 0.5), f"m{k}") for k in range(3)]
    one = (tmp_path / "s" / f"{ids[0]}.npz").stat().st_size
    for k, mid in enumerate(ids):  # distinct, increasing access times: 0 oldest
        os.utime(tmp_path / "s" / f"{mid}.npz", (time.time() - 100 + k, time.time() - 100 + k))
    assert d.get(ids[0]) is not None  # read: now the most recent
    d.max_bytes = int(3.5 * one)
    new = d.put(OccupancyGrid(np.random.default_rng(9).random((200, 200)) < 0.5), "m9")
    assert set(d.ids()) == {ids[0], ids[2], new}  # the least recently used (ids[1]) went


def test_shared_maps_cannot_be_deleted(tmp_path):
    from cprpn.bench.suites import default_maps_dir

    if default_maps_dir() is None:
        pytest.skip("shared maps not found")
    with TestClient(create_app(Limits(workers=1), store_dir=tmp_path / "s")) as c:
        shared = c.get("/v1/maps").json()["maps"][0]["id"]
        r = c.delete(f"/v1/maps/{shared}")
        assert r.status_code == 403 and "shared" in r.json()["error"]
