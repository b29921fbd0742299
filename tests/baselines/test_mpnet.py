"""MPNet baseline: model, waypoint targets, loss, and the planner (neural stages + fallback)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from cprpn.baselines import mpnet
from cprpn.baselines.mpnet_planner import MPNetPlanner, _View
from cprpn.baselines.train import make_optimizer
from cprpn.data.encoding import encode_input
from cprpn.errors import ConfigError, WeightsError
from cprpn.maps.forest import random_forest
from cprpn.planning.base import Status
from cprpn.planning.problem import Problem
from cprpn.planning.stop import iterations, time_limit
from cprpn.planning.validate import validate_path
from cprpn.search.connectivity import free_components, reachable


def _item(seed: int, size: int = 64) -> dict:
    """A training item like CorridorDataset's: a map with a wall and an any-angle path round it."""
    rng = np.random.default_rng(seed)
    free = np.ones((size, size), bool)
    gap = int(rng.integers(10, size - 10))
    free[:, 30:34] = False
    free[gap - 3:gap + 3, 30:34] = True
    start = np.array([rng.uniform(3, 25), rng.uniform(3, size - 4)])
    goal = np.array([rng.uniform(38, size - 4), rng.uniform(3, size - 4)])
    path = np.array([start, [29.0, gap], [34.0, gap], goal])
    return {"input": torch.from_numpy(encode_input(free, start, goal)),
            "start": torch.tensor(start, dtype=torch.float32),
            "goal": torch.tensor(goal, dtype=torch.float32),
            "path": torch.tensor(path, dtype=torch.float32)}


def _forest_query():
    free = random_forest(5, "sparse", size_px=96).inflate(0.1).free
    labels, _ = free_components(free)
    cells = np.argwhere(labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1)
    start = tuple(float(v) for v in cells[np.argmin(cells.sum(1))][::-1])
    goal = tuple(float(v) for v in cells[np.argmax(cells.sum(1))][::-1])
    assert reachable(free, start, goal)
    return free, start, goal


@pytest.fixture(scope="module")
def tiny_model() -> mpnet.MPNet:
    torch.manual_seed(0)
    return mpnet.build_model(mpnet.TINY_CONFIG)


# -- model ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("config", [mpnet.TINY_CONFIG, mpnet.DEFAULT_CONFIG], ids=["tiny", "default"])
def test_forward_backward(config):
    torch.manual_seed(0)
    model = mpnet.build_model(config)
    items = [_item(0), _item(1)]
    loss, stats = mpnet.training_loss(model, items, np.random.default_rng(0))
    assert loss.ndim == 0 and torch.isfinite(loss) and stats["paths"] == 2 and stats["waypoints"] > 6
    loss.backward()
    first_conv, first_linear = model.encoder[0], model.mlp[0]
    assert first_conv.weight.grad.abs().sum() > 0 and first_linear.weight.grad.abs().sum() > 0
    out = model(torch.stack([it["input"][:1] for it in items]), torch.zeros(2, 2), torch.ones(2, 2))
    assert out.shape == (2, 2) and out.abs().max() <= 1.0  # Tanh output
    assert model.config.to_dict() == mpnet.make_config(config).to_dict()


def test_default_model_ships_small_and_takes_any_view():
    model = mpnet.build_model(mpnet.DEFAULT_CONFIG)
    assert sum(p.numel() for p in model.parameters()) * 4 < 5e6  # a few MB as float32
    drops = [m for m in model.mlp if isinstance(m, torch.nn.Dropout)]
    assert len(drops) == len(mpnet.DEFAULT_CONFIG["hidden"]) - 1 and all(d.p == 0.5 for d in drops)
    side = model.min_input_side
    for shape in ((side, side), (240, 240), (320, 200)):
        assert model.encode(torch.zeros(1, 1, *shape)).shape == model.encode(torch.zeros(1, 1, 240, 240)).shape
    with pytest.raises(RuntimeError):
        model.encode(torch.zeros(1, 1, side - 1, side - 1))


def test_config_is_strict():
    with pytest.raises(ConfigError, match="unknown keys"):
        mpnet.build_model({**mpnet.TINY_CONFIG, "widths": [3]})
    with pytest.raises(ConfigError, match="dropout"):
        mpnet.build_model({**mpnet.TINY_CONFIG, "dropout": 1.0})
    with pytest.raises(ConfigError, match="path"):
        item = _item(0)
        del item["path"]
        mpnet.training_loss(mpnet.build_model(mpnet.TINY_CONFIG), [item], np.random.default_rng(0))


def test_training_loss_overfits_one_batch():
    """20 optimiser steps on one batch lower the (dropout-free) loss: the targets are learnable."""
    torch.manual_seed(0)
    model = mpnet.build_model(mpnet.TINY_CONFIG)
    items = [_item(s) for s in range(4)]
    rng = np.random.default_rng(0)

    def eval_loss() -> float:
        model.eval()
        with torch.no_grad():
            value = float(mpnet.training_loss(model, items, rng)[0])
        model.train()
        return value

    opt = make_optimizer(model, {**mpnet.TRAIN_RECIPE, "lr": 1e-2})
    before = eval_loss()
    for _ in range(20):
        opt.zero_grad()
        mpnet.training_loss(model, items, rng)[0].backward()
        opt.step()
    assert eval_loss() < 0.5 * before


# -- targets ----------------------------------------------------------------------------------------
def test_resample_path_keeps_corners_and_spacing():
    path = np.array([[0.0, 0.0], [25.0, 0.0], [25.0, 0.0], [25.0, 3.0], [55.0, 43.0]])
    wp = mpnet.resample_path(path, 10.0)
    steps = np.hypot(*np.diff(wp, axis=0).T)
    assert np.array_equal(wp[0], path[0]) and np.array_equal(wp[-1], path[-1])
    assert steps.max() <= 10.0 + 1e-9 and steps.min() > 0
    for corner in path[1:-1]:
        assert np.any(np.all(wp == corner, axis=1))
    # 25 px -> 3 pieces of 8.33, 3 px -> 1 piece, 50 px -> 5 pieces of 10
    assert len(wp) == 1 + 3 + 1 + 5
    assert np.allclose(steps[:3], 25 / 3) and np.allclose(steps[4:], 10.0)
    assert len(mpnet.resample_path([[4.0, 4.0], [4.0, 4.0]], 10.0)) == 1
    with pytest.raises(ConfigError):
        mpnet.resample_path(path, 0.0)


def test_normalise_round_trip_and_view_transform():
    pts = np.array([[-0.5, -0.5], [239.5, 119.5], [10.0, 20.0]])
    u = mpnet.normalise(pts, (120, 240))
    assert np.allclose(u[0], -1) and np.allclose(u[1], 1)
    assert np.allclose(mpnet.denormalise(u, (120, 240)), pts)
    free = np.ones((100, 150), bool)  # bare mask: 0.05 m/px, seen at 0.1 m/px -> 50 x 75, padded to 75
    view = _View(Problem(free, (3.0, 4.0), (140.0, 90.0)), 0.1, 320, 63)
    assert view.side == 75 and view.free[:12].sum() == 0 and view.free[13:62].all()
    for p in ((3.0, 4.0), (140.0, 90.0), (70.5, 41.5)):
        assert np.allclose(view.from_unit(view.to_unit(p)), p)


# -- planner ----------------------------------------------------------------------------------------
def test_fallback_gives_a_valid_path(tiny_model):
    free, start, goal = _forest_query()
    res = MPNetPlanner(model=tiny_model, fallback=True).plan(free, start, goal)
    assert res.status == Status.OK and res.planner == "mpnet"
    assert validate_path(free, res.path, start, goal).ok
    assert tuple(res.path[0]) == start and tuple(res.path[-1]) == goal
    info = res.info
    assert info["neural_steps"] >= 1 and info["vertices"] >= info["neural_steps"]
    assert info["fallback_used"] != info["neural_success"]  # an untrained net usually needs it
    assert {"inference", "neural", "total"} <= set(res.timings)
    assert 0 < res.timings["inference"] <= res.timings["total"]
    again = MPNetPlanner(model=tiny_model, fallback=True).plan(free, start, goal)
    assert np.array_equal(again.path, res.path)  # seeded dropout: repeatable


@pytest.mark.parametrize("seed", range(4))
def test_neural_only_never_returns_an_invalid_path(tiny_model, seed):
    free, start, goal = _forest_query()
    res = MPNetPlanner(model=tiny_model, fallback=False, seed=seed).plan(free, start, goal)
    assert res.planner == "mpnet-neural" and not res.info["fallback_used"]
    assert res.status in (Status.OK, Status.NOT_FOUND)  # gave up: not found, never NO_PATH
    if res.status == Status.OK:
        assert res.info["neural_success"] and validate_path(free, res.path, start, goal).ok
    else:
        assert res.info["neural_failed"] and len(res.path) == 0 and res.info["reason"]


class _GapNet(mpnet.MPNet):
    """Always predicts the same point (the wall's gap): the neural stage alone must succeed."""

    def __init__(self, target_unit) -> None:
        super().__init__(mpnet.make_config(mpnet.TINY_CONFIG))
        self.target = torch.tensor(np.asarray(target_unit, dtype=np.float32)[None])

    def step(self, encoding, current, goal):
        return self.target.expand(len(current), 2)


def test_neural_stage_success_needs_no_fallback():
    free = np.ones((64, 64), bool)
    free[:, 30:34] = False
    free[34:52, 30:34] = True
    start, goal, gap = (10.0, 10.0), (55.0, 10.0), (31.5, 42.5)
    net = _GapNet(mpnet.normalise(gap, (64, 64)))  # at 0.05 m/px the view is the map itself
    res = MPNetPlanner(model=net, resolution_m=0.05).plan(free, start, goal)
    assert res.status == Status.OK and not res.info["fallback_used"] and res.info["neural_success"]
    assert res.info["neural_steps"] == 1 and res.info["replan_rounds"] == 0
    assert np.allclose(res.path, [start, gap, goal]) and validate_path(free, res.path, start, goal).ok


def test_dropout_stays_on_at_inference(tiny_model):
    planner = MPNetPlanner(model=tiny_model)
    assert all(m.training for m in planner.model.mlp if isinstance(m, torch.nn.Dropout))
    enc = torch.zeros(1, planner.model.mlp[0].in_features - 4)
    outs = {tuple(planner.model.step(enc, torch.zeros(1, 2), torch.ones(1, 2))[0].tolist()) for _ in range(5)}
    assert len(outs) > 1


@pytest.mark.parametrize("fallback", [True, False])
def test_disconnected_is_no_path(tiny_model, fallback):
    free = np.ones((48, 48), bool)
    free[:, 23:25] = False
    res = MPNetPlanner(model=tiny_model, fallback=fallback).plan(free, (5.0, 5.0), (40.0, 40.0))
    assert res.status == Status.NO_PATH and len(res.path) == 0 and res.info["reason"]


def test_start_equal_to_goal(tiny_model):
    free, start, _ = _forest_query()
    res = MPNetPlanner(model=tiny_model).plan(free, start, start)
    assert res.status == Status.OK and len(res.path) == 2 and res.length_px == 0.0


def test_stop_condition_is_honoured(tiny_model):
    free, start, goal = _forest_query()
    planner = MPNetPlanner(model=tiny_model)
    res = planner.plan(free, start, goal, stop=time_limit(1e-4))
    assert res.status == Status.TIMEOUT and res.timings["total"] < 0.5 and len(res.path) == 0
    res = planner.plan(free, start, goal, stop=iterations(1))
    assert res.status == Status.TIMEOUT and res.info["neural_steps"] <= 1


def test_missing_weights_is_one_line(tmp_path):
    with pytest.raises(WeightsError) as err:
        MPNetPlanner(weights=tmp_path / "absent.pt")
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError):
        MPNetPlanner(model=torch.nn.Linear(2, 2))


def test_checkpoint_round_trip_and_default_weights(tmp_path, monkeypatch, tiny_model):
    checkpoint = pytest.importorskip("cprpn.baselines.checkpoint")
    path = tmp_path / "mpnet.pt"
    checkpoint.save_baseline(path, "mpnet", mpnet.TINY_CONFIG, tiny_model,
                             extra={"planning": {"resolution_m": 0.1, "max_input_side": 200}})
    planner = MPNetPlanner(weights=path)
    assert planner.max_input_side == 200 and planner.weights_name == "mpnet.pt"
    free, start, goal = _forest_query()
    ref = MPNetPlanner(model=tiny_model).plan(free, start, goal)
    res = planner.plan(free, start, goal)
    assert res.status == Status.OK and np.array_equal(res.path, ref.path)  # same weights, same seed
    monkeypatch.setattr(checkpoint, "default_baseline_weights", lambda name: tmp_path / f"{name}-absent.pt")
    with pytest.raises(WeightsError, match=r"mpnet-absent\.pt") as err:
        MPNetPlanner()
    assert "\n" not in str(err.value)
