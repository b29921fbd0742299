"""``heuristic_weight`` over HTTP means what ``cprpn plan --heuristic-weight`` means: weighted
search for the planners whose capabilities say so (the registry's ``weighted``), W >= 1, refused
(422, naming the field) for any other planner or value."""
import io

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx2")

from fastapi.testclient import TestClient

from cprpn.planning.problem import Problem
from cprpn.planning.registry import get_planner
from cprpn.serve import Limits, create_app


def _map() -> np.ndarray:
    """A 60 x 80 free mask with a wall that a search has to go around."""
    free = np.ones((60, 80), dtype=bool)
    free[10:50, 40] = False
    return free


@pytest.fixture(scope="module")
def client_and_map():
    with TestClient(create_app(Limits(workers=1), maps_dir=None)) as c:
        buf = io.BytesIO()
        np.save(buf, ~_map())  # a .npy upload is the occupancy
        r = c.post("/v1/maps", files=[("files", ("wall.npy", buf.getvalue()))])
        assert r.status_code == 201, r.text
        yield c, r.json()["id"]


def _plan(c, map_id, **extra):
    return c.post("/v1/plan", json={"map_id": map_id, "start": [5, 30], "goal": [75, 28], "planner": "astar",
                                    "robot_radius_m": 0.0, "layers": False, **extra})


def test_heuristic_weight_is_the_planners_weighted_search(client_and_map):
    c, map_id = client_and_map
    plain, weighted = _plan(c, map_id), _plan(c, map_id, heuristic_weight=3.0)
    assert plain.status_code == 200 and weighted.status_code == 200, weighted.text
    plain, weighted = plain.json(), weighted.json()
    direct = get_planner("astar", heuristic_weight=3.0).solve(Problem(_map(), (5, 30), (75, 28)))
    assert weighted["length_px"] == pytest.approx(direct.length_px)
    assert weighted["info"]["expanded"] == direct.info["expanded"] < plain["info"]["expanded"]
    assert plain["length_px"] <= weighted["length_px"] <= 3.0 * plain["length_px"]
    assert _plan(c, map_id, heuristic_weight=1).status_code == 200  # an integer is a number


@pytest.mark.parametrize("extra, words", [
    ({"heuristic_weight": 0.5}, "heuristic_weight must be a number >= 1, got 0.5"),
    ({"heuristic_weight": True}, "heuristic_weight must be a number >= 1"),
    ({"heuristic_weight": "2"}, "heuristic_weight must be a number >= 1"),
    ({"heuristic_weight": 2.0, "planner": "anyangle"},
     "heuristic_weight applies to planner cprpn-hybrid, astar, hybrid-astar only, not anyangle"),
])
def test_bad_heuristic_weights_are_422_naming_the_field(client_and_map, extra, words):
    c, map_id = client_and_map
    r = _plan(c, map_id, **extra)
    assert r.status_code == 422 and words in r.json()["error"], r.text


def test_planners_lists_the_weighted_planners(client_and_map):
    c, _ = client_and_map
    body = c.get("/v1/planners").json()
    assert body["weighted_planners"] == ["cprpn-hybrid", "astar", "hybrid-astar"]  # registry order
    assert body["threshold_planners"] == ["cprpn", "auto", "cprpn-rrtstar", "cprpn-hybrid", "cprpn-rs-rrtstar"]
    assert body["kinematic_planners"] == ["cprpn-hybrid", "hybrid-astar", "rs-rrtstar", "rs-bitstar",
                                          "rs-rrtstar-masked", "cprpn-rs-rrtstar"]
    assert body["defaults"]["heuristic_weight"] is None
