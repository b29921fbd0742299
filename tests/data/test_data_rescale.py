"""What the network sees: resampling rules, the predictor's view, and the training views."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cprpn.data.rescale import (downsample_mask, network_factor, network_shape, to_network_point,
                                upsample_mask)
from cprpn.maps.forest import random_forest
from cprpn.maps.grid import OccupancyGrid
from cprpn.models.checkpoint import save_checkpoint
from cprpn.models.cprpn import build_model
from cprpn.models.memory import estimate_peak_bytes
from cprpn.planning.learned import LearnedPlanner
from cprpn.planning.problem import Problem
from cprpn.planning.validate import validate_path


def test_factor_follows_resolution_and_cap():
    assert network_factor((480, 480), 0.05, 0.1) == 2.0           # 0.05 m map, 0.1 m network
    assert network_factor((480, 480), 0.05, 0.05) == 1.0
    assert network_factor((480, 480), 0.2, 0.05) == 1.0           # never upsampled
    assert network_factor((480, 480), None, 0.1) == 1.0           # bare mask: network's own scale
    assert network_factor((3840, 1920), 0.05, 0.1, max_side=480) == 8.0  # cap on the longer side
    assert network_shape((480, 360), 2.0) == (240, 180)


def test_downsampling_keeps_half_free_cells_and_points_map_to_centres():
    m = np.zeros((4, 4), bool)
    m[:, :2] = True          # left half free
    m[0, 2] = True           # one quarter of the top-right 2x2 block
    low = downsample_mask(m, (2, 2))
    assert low.tolist() == [[True, False], [True, False]]
    # pixel centre convention: map pixels 0 and 1 lie under network pixel 0, centred at 0.5
    assert to_network_point((0.5, 0.5), (4, 4), (2, 2)) == (0.0, 0.0)
    assert to_network_point((3.0, 3.0), (4, 4), (2, 2)) == (1.0, 1.0)  # clamped inside
    up = upsample_mask(low, (4, 4))
    assert up.shape == (4, 4) and up[:, :2].all() and not up[:, 2:].any()


@pytest.fixture(scope="module")
def half_res_ckpt(tmp_path_factory):
    """A tiny checkpoint whose network works at 0.1 m/px (2x the forests' pixels)."""
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("w") / "half.pt"
    save_checkpoint(path, build_model("tiny"), planning={"resolution_m": 0.1, "max_input_side": 64})
    return path


def test_predictor_sees_the_map_at_its_training_resolution(half_res_ckpt):
    grid = random_forest(3, "sparse", size_px=96).inflate(0.1)       # 0.05 m/px
    free = grid.free
    cells = np.argwhere(free)
    s = tuple(float(v) for v in cells[0][::-1])
    g = tuple(float(v) for v in cells[-1][::-1])
    planner = LearnedPlanner(weights=half_res_ckpt, backend="inference_mode")
    prop = planner.propose(Problem(grid, s, g))
    assert prop.view.factor == 2.0 and prop.prob.shape == (48, 48)
    assert prop.region.shape == free.shape and prop.prob_on_map().shape == free.shape
    # a bare mask is taken to be at 0.05 m/px, like a bare image; at 0.1 m/px it is seen at its
    # own pixels, up to the cap of 64
    assert planner.propose(Problem(free, s, g)).prob.shape == (48, 48)
    assert planner.propose(Problem(free, s, g, resolution=0.1)).prob.shape == (64, 64)
    res = planner.plan(grid, s, g)
    assert res.success and validate_path(free, res.path, s, g).ok
    assert res.info["network_input"] == [48, 48]


def test_view_is_coarsened_until_the_memory_estimate_fits(half_res_ckpt):
    planner = LearnedPlanner(weights=half_res_ckpt, backend="inference_mode", max_input_side=4096)
    cfg = planner.predictor.model.config
    limit = estimate_peak_bytes(cfg, 128, 128)  # room for a 128 px view, not for 512
    planner = LearnedPlanner(weights=half_res_ckpt, backend="inference_mode", max_input_side=4096,
                             max_bytes=limit)
    grid = OccupancyGrid(np.zeros((512, 512), bool), resolution=0.1)
    view = planner.predictor.view(Problem(grid, (5.0, 5.0), (500.0, 500.0)))
    assert max(view.free.shape) <= 128 and view.factor >= 4.0
    res = planner.plan(grid, (5.0, 5.0), (500.0, 500.0))  # plans instead of failing
    assert res.success


def test_training_views_match_the_predictor(tmp_path):
    from cprpn.data.build import build_dataset
    from cprpn.data.store import CorridorDataset

    build_dataset(tmp_path / "d", n_envs=2, pairs_per_env=2, size_px=96, workers=1, progress=False)
    plain = CorridorDataset(tmp_path / "d")
    ds = CorridorDataset(tmp_path / "d", augment=True, net_scale=(2.0, 3.0), net_size=48)
    ks = {round(ds.scale_of(i), 6) for i in range(len(ds))}
    assert len(ks) == len(ds) and all(2.0 <= k <= 3.0 for k in ks)
    for i in range(len(ds)):
        item = ds[i]
        assert item["input"].shape == (2, 48, 48) and item["target"].shape == (48, 48)
        free, target = item["free"].numpy(), item["target"].numpy().astype(bool)
        assert target.any() and not (target & ~free).any()
        for key in ("start", "goal"):
            x, y = item[key].tolist()
            assert 0 <= x <= 47 and 0 <= y <= 47
    val = CorridorDataset(tmp_path / "d", net_scale=(2.0, 3.0), net_size=48)
    assert all(val.scale_of(i) == 2.0 for i in range(len(val)))  # no augmentation: k = lo
    assert plain[0]["input"].shape == (2, 96, 96)


def test_plan_png_draws_the_coarse_view_on_the_map(half_res_ckpt, tmp_path):
    """`cprpn plan --png` with weights that see the map coarser than its pixels."""
    from cprpn.cli import main
    from cprpn.maps.io import save_map

    grid = random_forest(3, "sparse", size_px=96)
    save_map(grid, tmp_path / "m.yaml")
    free = grid.inflate().free
    cells = np.argwhere(free)
    s, g = cells[0][::-1], cells[-1][::-1]
    png = tmp_path / "p.png"
    rc = main(["plan", "--map", str(tmp_path / "m.yaml"), "--start", f"{s[0]},{s[1]}",
               "--goal", f"{g[0]},{g[1]}", "--planner", "cprpn", "--weights", str(half_res_ckpt),
               "--png", str(png)])
    assert rc == 0 and png.stat().st_size > 1000


def test_view_growth_slows_the_view_beyond_a_training_size_map():
    from cprpn.errors import ConfigError
    from cprpn.planning.predictor import PlanningMeta, view_factor

    def side(n, growth):
        p = Problem(np.ones((n, n), bool), (0.0, 0.0), (1.0, 1.0), resolution=0.05)
        return n / view_factor(p, 0.2, 320, growth)

    assert side(480, 0.55) == side(480, 1.0) == 120  # a training-size map: unchanged
    assert side(1920, 1.0) == 320 and round(side(1920, 0.55)) == 257  # 120 * 4 ** 0.55
    assert side(3840, 0.55) == side(3840, 1.0) == 320  # the cap binds either way
    assert side(240, 0.55) == 60  # smaller maps: the resolution rule alone
    meta = PlanningMeta.from_dict({"resolution_m": 0.2, "view_growth": 0.55})
    assert PlanningMeta.from_dict(meta.to_dict()) == meta and PlanningMeta.from_dict({}).view_growth == 1.0
    for bad in (0.0, 1.5):
        with pytest.raises(ConfigError, match="view_growth"):
            PlanningMeta.from_dict({"view_growth": bad})


def test_max_coarsening_is_a_floor_the_cap_yields_to():
    from cprpn.errors import ConfigError
    from cprpn.planning.predictor import PlanningMeta, view_factor

    def factor(n, res, coarsening):
        p = Problem(np.ones((n, n), bool), (0.0, 0.0), (1.0, 1.0), resolution=res)
        return view_factor(p, 0.2, 320, 0.55, coarsening)

    approx = pytest.approx
    assert factor(7680, 0.05, math.inf) == 24 and factor(7680, 0.05, 3.0) == approx(12)  # 0.6 m/px: 640²
    assert factor(3840, 0.05, 3.0) == approx(factor(3840, 0.05, math.inf)) == 12  # at the floor already
    assert factor(1920, 0.05, 3.0) == factor(1920, 0.05, math.inf)  # finer than the floor: unchanged
    assert factor(512, 1.0, math.inf) == 1.6 and factor(512, 1.0, 3.0) == 1.0  # 1 m/cell: its own pixels
    assert factor(1024, 1.0, 3.0) == 1.6 and factor(15360, 0.05, 3.0) == 24  # never beyond 2 x the cap
    meta = PlanningMeta.from_dict({"max_coarsening": 3})
    assert meta.max_coarsening == 3.0 and PlanningMeta.from_dict(meta.to_dict()) == meta
    assert PlanningMeta.from_dict({}).to_dict()["max_coarsening"] is None  # JSON-safe "no floor"
    assert PlanningMeta.from_dict(PlanningMeta.from_dict({}).to_dict()).max_coarsening == math.inf
    with pytest.raises(ConfigError, match="max_coarsening"):
        PlanningMeta.from_dict({"max_coarsening": 0.5})


def test_view_side_snaps_to_the_padding_multiple_when_that_is_cheap(tmp_path):
    path = tmp_path / "growth.pt"
    save_checkpoint(path, build_model("tiny"), planning={"resolution_m": 0.2, "max_input_side": 320,
                                                         "view_growth": 0.55})
    from cprpn.planning.predictor import Predictor

    pred = Predictor(path)

    def side(n):
        return max(pred.view(Problem(np.ones((n, n), bool), (0.0, 0.0), (1.0, 1.0), resolution=0.05)).free.shape)

    assert side(1920) == 256  # 257 by the growth rule: a 288 px forward; 256 loses 0.4 %
    assert side(480) == 120   # 96 would lose 20 %: kept
    assert side(3840) == 320
