"""The masked baseline planners: mask from a (tiny) network, OMPL inside it, MPT's EE rule."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from cprpn.baselines import mpt, unet
from cprpn.baselines.masked import masked_baseline
from cprpn.errors import WeightsError
from cprpn.maps.forest import random_forest
from cprpn.planning.base import Status
from cprpn.planning.registry import get_planner
from cprpn.planning.stop import first_solution, time_limit
from cprpn.planning.validate import validate_path
from cprpn.search.connectivity import free_components

QUICK = first_solution() | time_limit(5.0)
NAMES = {"unet-rrtstar": unet, "mpt-rrtstar": mpt, "mpt-irrtstar": mpt, "mpt-rrtstar-ee": mpt}


def _query():
    free = random_forest(3, "sparse", size_px=96).inflate(0.1).free
    labels, _ = free_components(free)
    cells = np.argwhere(labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1)
    start = tuple(float(v) for v in cells[np.argmin(cells.sum(1))][::-1])
    goal = tuple(float(v) for v in cells[np.argmax(cells.sum(1))][::-1])
    return free, start, goal


def _model(mod, path_logit: float):
    """A tiny model whose every token / pixel has logits (0, path_logit)."""
    torch.manual_seed(0)
    m = mod.build_model(mod.TINY_CONFIG)
    with torch.no_grad():
        m.head.weight.zero_()
        m.head.bias.copy_(torch.tensor([0.0, path_logit]))
    return m


@pytest.mark.parametrize("name", list(NAMES))
def test_solves_inside_a_full_mask(name):
    free, start, goal = _query()
    res = get_planner(name, model=_model(NAMES[name], 1.0)).plan(free, start, goal, stop=QUICK)
    assert res.status == Status.OK and res.planner == name, res.info
    assert validate_path(free, res.path, start, goal).ok
    assert res.timings["inference"] > 0 and res.timings["total"] >= res.timings["inference"]
    assert res.region_px == res.info["mask_px"] == int(free.sum())


def test_a_mask_missing_the_start_is_not_found_not_no_path():
    """Start and goal are connected: a mask that misses them is the planner's own failure
    (NOT_FOUND), never the proof of disconnection NO_PATH stands for."""
    free, start, goal = _query()
    res = get_planner("mpt-rrtstar", model=_model(mpt, -1.0)).plan(free, start, goal, stop=QUICK)
    assert res.status == Status.NOT_FOUND and res.info["no_path_scope"] == "mask"
    assert res.info["mask_px"] == 0 and "outside the mask" in res.info["reason"]
    assert not res.success and len(res.path) == 0


def test_a_disconnected_query_is_no_path_for_a_masked_baseline():
    free, start, goal = _query()
    free = free.copy()
    free[:, int(start[0]) + 3] = False  # a wall between start and goal
    free[int(start[1]) + 3, :] = False
    res = get_planner("mpt-rrtstar", model=_model(mpt, -1.0)).plan(free, start, goal, stop=QUICK)
    assert res.status == Status.NO_PATH


def test_ee_leaves_an_empty_mask_for_the_full_map():
    free, start, goal = _query()
    p = get_planner("mpt-rrtstar-ee", model=_model(mpt, -1.0), explore_after_s=0.2)
    res = p.plan(free, start, goal, stop=QUICK)
    assert res.status == Status.OK and validate_path(free, res.path, start, goal).ok
    assert res.info["explored_after_s"] is not None  # the full-map phase found it


def test_ee_grows_in_the_mask_then_on_the_full_map():
    """Mask = the start's patch only: the masked phase grows a tree there for 0.2 s, then the
    mask is lifted and the search reaches the goal on the full map."""
    free, start, goal = _query()
    model = _model(mpt, -1.0)
    p = masked_baseline(model=model, family="mpt", explore=True, explore_after_s=0.2)
    orig = p.proposer.propose

    def start_patch(problem, stop=None):
        proposal = orig(problem, stop)
        r, c = int(start[1]), int(start[0])
        proposal.region[max(r - 8, 0):r + 8, max(c - 8, 0):c + 8] = True
        proposal.region &= problem.free
        proposal.info["start_in_mask"] = True
        return proposal
    p.proposer.propose = start_patch
    res = p.plan(free, start, goal, stop=QUICK)
    assert res.status == Status.OK and res.info["start_in_mask"]
    assert res.info["explored_after_s"] >= 0.2


def test_missing_weights_are_a_weights_error(tmp_path, monkeypatch):
    with pytest.raises(WeightsError):
        get_planner("unet-rrtstar", weights=tmp_path / "none.pt")
    from cprpn.baselines import masked
    from cprpn.bench.methods import BuiltMethod, MethodUnavailable, get_method

    monkeypatch.setattr(masked, "default_baseline_weights", lambda name: tmp_path / f"{name}.pt")
    for method in ("unet-rrtstar", "mpt-rrtstar", "mpt-irrtstar", "mpt-rrtstar-ee"):
        with pytest.raises(MethodUnavailable, match="WeightsError"):
            BuiltMethod(get_method(method), time_limit_s=1.0)
