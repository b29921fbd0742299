"""Region planner: ground-truth corridors, perturbed and empty regions, the fallback ladder."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from cprpn.data.encoding import corridor_mask
from cprpn.errors import ConfigError
from cprpn.maps.forest import random_forest
from cprpn.planning.base import INVALID, NO_PATH, NOT_FOUND, OK, REASON_KEY
from cprpn.planning.region import RegionPlanner
from cprpn.planning.validate import assert_valid
from cprpn.search.anyangle import theta_star
from cprpn.search.connectivity import free_components

SIZE = 128
HALFWIDTH = 4.0


def _disk(shape, centre, radius):
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    return (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 <= radius ** 2


def _case(seed: int, min_dist: float = 70.0):
    """A 128 px forest, a far-apart connected start/goal pair, Theta* and its GT corridor."""
    free = random_forest(seed, size_px=SIZE).inflate(0.05).free
    labels, _ = free_components(free)
    big = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    cells = np.argwhere(labels == big)
    rng = np.random.default_rng(seed)
    while True:
        a, b = cells[rng.integers(len(cells), size=2)]
        if np.hypot(*(a - b)) >= min_dist:
            break
    start, goal = (float(a[1]), float(a[0])), (float(b[1]), float(b[0]))
    ref = theta_star(free, start, goal)
    assert ref.found
    return free, start, goal, ref, corridor_mask(free, ref.path, HALFWIDTH)


CASES = [_case(s) for s in range(5)]


def _mid(path, frac=0.5):
    """Point at fraction ``frac`` of a polyline's length."""
    d = np.r_[0, np.cumsum(np.hypot(*np.diff(path, axis=0).T))]
    t = frac * d[-1]
    i = min(int(np.searchsorted(d, t, side="right")) - 1, len(path) - 2)
    u = (t - d[i]) / max(d[i + 1] - d[i], 1e-12)
    return path[i] + u * (path[i + 1] - path[i])


@pytest.mark.parametrize("k", range(len(CASES)))
def test_gt_corridor_in_region_and_near_optimal(k):
    free, start, goal, ref, corridor = CASES[k]
    res = RegionPlanner().plan(free, start, goal, corridor)
    assert res.status == OK and res.rung == 0
    assert_valid(free, res.path, start, goal)
    assert res.length_px <= 1.03 * ref.length
    assert res.region_px == int(corridor.sum())
    assert res.info["raw_length_px"] >= res.info["shortcut_length_px"] - 1e-9
    for stage in ("components", "skeleton", "graph", "search", "refine", "shortcut", "total"):
        assert stage in res.timings or res.info.get("direct")


@pytest.mark.parametrize("skeleton", ["skeletonize", "medial_axis"])
def test_other_skeletons(skeleton):
    free, start, goal, ref, corridor = CASES[0]
    res = RegionPlanner(skeleton=skeleton).plan(free, start, goal, corridor)
    assert res.rung == 0
    assert_valid(free, res.path, start, goal)
    assert res.length_px <= 1.03 * ref.length


def test_deterministic():
    free, start, goal, _, corridor = CASES[1]
    a = RegionPlanner().plan(free, start, goal, corridor)
    b = RegionPlanner().plan(free.copy(), start, goal, corridor.copy())
    assert np.array_equal(a.path, b.path)
    holed = corridor & ~_disk(free.shape, _mid(CASES[1][3].path, 0.4), 20)
    a = RegionPlanner().plan(free, start, goal, holed)
    b = RegionPlanner().plan(free, start, goal, holed)
    assert a.rung == b.rung and np.array_equal(a.path, b.path)


def test_raw_path_without_shortcut_is_valid_and_longer():
    free, start, goal, ref, corridor = CASES[2]
    raw = RegionPlanner(shortcut=False).plan(free, start, goal, corridor)
    assert raw.rung == 0
    assert_valid(free, raw.path, start, goal)
    assert raw.length_px > ref.length
    # the skeleton path stays inside the region except where refined around blocked corners
    cells = np.floor(raw.path[:, ::-1] + 0.5).astype(int)
    assert corridor[cells[:, 0], cells[:, 1]].mean() > 0.95


def test_smooth_option_valid_and_not_longer():
    free, start, goal, _, corridor = CASES[3]
    plain = RegionPlanner().plan(free, start, goal, corridor)
    smoothed = RegionPlanner(smooth=True).plan(free, start, goal, corridor)
    assert_valid(free, smoothed.path, start, goal)
    assert smoothed.length_px <= plain.length_px + 1e-9
    assert "smooth_length_px" in smoothed.info


def test_holes_spurs_blobs_stay_in_region():
    free, start, goal, ref, corridor = CASES[0]
    rng = np.random.default_rng(7)
    region = corridor.copy()
    # holes: small disks removed inside the corridor away from start/goal
    for frac in (0.3, 0.6):
        region &= ~_disk(free.shape, _mid(ref.path, frac), 1.5)
    # spurs: thin straight branches leaving the corridor
    for frac in (0.2, 0.5, 0.8):
        p = _mid(ref.path, frac)
        ang = rng.uniform(0, 2 * np.pi)
        for t in np.linspace(0, 25, 60):
            x, y = np.round(p + t * np.array([np.cos(ang), np.sin(ang)])).astype(int)
            if 0 <= x < SIZE and 0 <= y < SIZE:
                region[y, x] = True
    # blobs: disconnected extra pieces elsewhere
    for _ in range(3):
        region |= _disk(free.shape, rng.uniform(0, SIZE, 2), 5)
    res = RegionPlanner().plan(free, start, goal, region)
    assert res.status == OK and res.rung == 0
    assert_valid(free, res.path, start, goal)
    assert res.length_px <= 1.05 * ref.length


def test_thin_gap_is_closed_by_dilation():
    free, start, goal, ref, corridor = CASES[1]
    p = _mid(ref.path)
    d = np.diff(ref.path, axis=0)
    # a 2 px wide cut across the corridor, perpendicular to the path at its middle
    seg = d[np.argmax(np.cumsum(np.hypot(*d.T)) >= 0.5 * ref.length)]
    n = np.array([-seg[1], seg[0]]) / np.hypot(*seg)
    yy, xx = np.mgrid[:SIZE, :SIZE]
    along = (xx - p[0]) * seg[0] / np.hypot(*seg) + (yy - p[1]) * seg[1] / np.hypot(*seg)
    across = (xx - p[0]) * n[0] + (yy - p[1]) * n[1]
    cut = corridor & ~((np.abs(along) <= 1.0) & (np.abs(across) <= 3 * HALFWIDTH))
    assert ndimage.label(cut)[1] >= 2
    res = RegionPlanner().plan(free, start, goal, cut)
    assert res.status == OK and res.rung == 1 and res.info["dilation_px"] == 2
    assert_valid(free, res.path, start, goal)


def test_wide_gap_is_bridged():
    free, start, goal, ref, corridor = CASES[2]
    cut = corridor & ~_disk(free.shape, _mid(ref.path), 14)
    res = RegionPlanner().plan(free, start, goal, cut)
    assert res.status == OK and res.rung == 2
    assert res.info["bridge"] == "ok" and res.info["bridge_gap_px"] > 16
    assert_valid(free, res.path, start, goal)
    assert res.length_px <= 1.05 * ref.length


def test_empty_region_goes_to_full_map():
    free, start, goal, ref, _ = CASES[3]
    res = RegionPlanner().plan(free, start, goal, np.zeros_like(free))
    assert res.status == OK and res.rung == 3 and res.region_px == 0
    assert_valid(free, res.path, start, goal)
    assert res.length_px <= ref.length + 1e-6
    off = RegionPlanner(allow_full_map=False).plan(free, start, goal, np.zeros_like(free))
    assert off.status == NOT_FOUND and "disabled" in off.info["reason"]  # connected: not NO_PATH


def test_no_region_means_whole_map():
    free, start, goal, ref, _ = CASES[4]
    res = RegionPlanner().plan(free, start, goal, None)
    assert res.status == OK and res.rung == 0 and res.region_px == int(free.sum())
    assert_valid(free, res.path, start, goal)
    assert res.length_px <= 1.05 * ref.length


def test_start_and_goal_outside_region_are_hooked_up():
    free, start, goal, ref, corridor = CASES[4]
    region = corridor & ~_disk(free.shape, start, 5) & ~_disk(free.shape, goal, 5)
    res = RegionPlanner().plan(free, start, goal, region)
    assert res.rung == 0
    assert res.info["hookup_start"] == "astar" and res.info["hookup_goal"] == "astar"
    assert_valid(free, res.path, start, goal)


def test_fractional_start_goal_are_returned_exactly():
    free, start, goal, _, corridor = CASES[0]
    s = (start[0] + 0.3, start[1] - 0.2)
    g = (goal[0] - 0.4, goal[1] + 0.1)
    res = RegionPlanner().plan(free, s, g, corridor)
    assert_valid(free, res.path, s, g)


def test_disconnected_is_no_path_and_bad_points_invalid():
    free = np.ones((40, 40), dtype=bool)
    free[:, 20] = False
    region = np.zeros_like(free)
    region[10, 5:35] = True
    for reg in (region, None):
        res = RegionPlanner().plan(free, (5.0, 10.0), (34.0, 10.0), reg)
        assert res.status == NO_PATH and res.rung is None and len(res.path) == 0
        assert "not connected" in res.info["reason"]
    bad = RegionPlanner().plan(free, (20.0, 10.0), (34.0, 10.0), region)
    assert bad.status == INVALID and "start" in bad.info[REASON_KEY]


def _pinch():
    """A region whose only link is a diagonal pinch: the skeleton steps across a blocked corner."""
    free = np.ones((30, 30), dtype=bool)
    free[15, 14] = False
    free[14, 15] = False
    region = np.zeros_like(free)
    region[5:15, 5:15] = True
    region[15:25, 15:25] = True
    region[15, 15] = region[14, 14] = True
    region[13, 15:17] = region[14, 16] = True  # a 4-connected detour around the blocked corner
    return free, region


def test_corner_cutting_skeleton_step_is_refined():
    free, region = _pinch()
    res = RegionPlanner(shortcut=False).plan(free, (6.0, 6.0), (24.0, 24.0), region)
    assert res.status == OK and res.rung == 0 and res.info["refined_segments"] >= 1
    assert "route_fallback" not in res.info
    assert_valid(free, res.path, (6.0, 6.0), (24.0, 24.0))


def test_skeleton_route_beyond_its_repair_budget_falls_back_to_theta_star_in_the_region(monkeypatch):
    # a 7680² query's rung-2 bridge needed more than _MAX_REFINEMENTS repairs, and the ladder went
    # on to a full-map search that ran out of time; the component holds a path, so search it
    import cprpn.planning.region as region_mod

    free, region = _pinch()
    monkeypatch.setattr(region_mod, "_MAX_REFINEMENTS", 0)
    res = RegionPlanner(shortcut=False).plan(free, (6.0, 6.0), (24.0, 24.0), region)
    assert res.status == OK and res.rung == 0 and res.info["route_fallback"] == "anyangle"
    assert_valid(free, res.path, (6.0, 6.0), (24.0, 24.0))
    path_cells = np.floor(res.path + 0.5).astype(int)
    assert region[path_cells[:, 1], path_cells[:, 0]].all()  # its vertices stay in the region


def test_bad_options_raise():
    with pytest.raises(ConfigError):
        RegionPlanner(skeleton="voronoi-please")
    with pytest.raises(ConfigError):
        RegionPlanner(dilation_steps=(0,))
    free = np.ones((10, 10), dtype=bool)
    with pytest.raises(ConfigError):
        RegionPlanner().plan(free, (1.0, 1.0), (8.0, 8.0), np.ones((5, 5), dtype=bool))


def test_salt_noise_holes_are_filled():
    free, start, goal, ref, _ = CASES[2]
    corridor = corridor_mask(free, ref.path, 6.0)
    noisy = corridor & (np.random.default_rng(5).random(corridor.shape) >= 0.05)
    noisy[int(start[1]), int(start[0])] = noisy[int(goal[1]), int(goal[0])] = True
    clean = RegionPlanner().plan(free, start, goal, corridor)
    filled = RegionPlanner().plan(free, start, goal, noisy)
    raw = RegionPlanner(fill_holes_px=0).plan(free, start, goal, noisy)
    assert filled.rung == raw.rung == 0
    assert filled.info["skeleton_nodes"] <= 1.3 * clean.info["skeleton_nodes"]
    assert raw.info["skeleton_nodes"] > 1.4 * clean.info["skeleton_nodes"]  # loops around the holes
    for res in (filled, raw):
        assert_valid(free, res.path, start, goal)
        assert res.length_px <= 1.03 * ref.length


def test_region_is_a_mask_not_a_probability_map():
    free, start, goal, _, corridor = CASES[3]
    a = RegionPlanner().plan(free, start, goal, corridor.astype(np.uint8))  # 0/1 is a mask
    b = RegionPlanner().plan(free, start, goal, corridor)
    assert a.region_px == b.region_px and np.array_equal(a.path, b.path)
    with pytest.raises(ConfigError):  # cutting probabilities is the region rule's job
        RegionPlanner().plan(free, start, goal, np.where(corridor, 0.8, 0.3).astype(np.float32))


@pytest.mark.parametrize("full_map_planner", ["anyangle", "astar"])
def test_full_map_rung_can_be_interrupted(full_map_planner):
    free = random_forest(3).inflate(0.1).free  # 480 px: the search needs several chunks
    planner = RegionPlanner(full_map_planner=full_map_planner)
    start, goal = (5.0, 5.0), (470.0, 468.0)
    stopped = planner._full_map_search(free, start, goal, should_stop=lambda: True)
    assert stopped.stopped and not stopped.found
    done = planner._full_map_search(free, start, goal, should_stop=lambda: False)
    assert done.found and not done.stopped and tuple(done.path[0]) == start
    assert_valid(free, done.path, start, goal)


@pytest.mark.parametrize("k", range(3))
def test_anyangle_route_is_the_shortest_path_the_region_holds(k):
    from cprpn.data.encoding import path_pixels

    free, start, goal, ref, corridor = CASES[k]
    whole = np.ones_like(free)  # the whole map as region: Theta* on it is the full-map optimum
    fast = RegionPlanner(route="anyangle").plan(free, start, goal, whole)
    skel = RegionPlanner().plan(free, start, goal, whole)
    assert fast.status == OK and fast.rung == 0 and fast.info["route"] == "anyangle"
    assert_valid(free, fast.path, start, goal)
    assert fast.length_px <= ref.length + 1e-6
    assert fast.length_px <= 1.002 * skel.length_px  # skeleton + shortcut can tie it (never beat it by more)
    narrow = corridor & ~_disk(free.shape, _mid(ref.path, 0.5), 1)  # still joins start and goal
    res = RegionPlanner(route="anyangle", shortcut=False).plan(free, start, goal, corridor)
    assert res.rung == 0 and path_pixels(res.path, free.shape)[~corridor].sum() == 0
    assert RegionPlanner(route="anyangle").plan(free, start, goal, narrow).status == OK
    with pytest.raises(ConfigError):
        RegionPlanner(route="voronoi-please")


def test_a_start_on_a_pixel_border_outside_the_region_is_joined_not_an_exception():
    """A point on a pixel border touches two pixels; when only its own pixel is in the region,
    the skeleton hook-up on the region's crop used to raise InvalidPointError (found through
    the ROS node on a walled warehouse map)."""
    free = np.ones((40, 60), bool)
    free[9:14, 30] = False  # a post in the aisle: the start does not see the goal
    region = np.zeros_like(free)
    region[7:16, 6:55] = True  # holds the start's own pixel (col 6), not col 5 it also touches
    res = RegionPlanner().plan(free, (5.5, 11.0), (50.0, 11.0), region)
    assert res.status == OK and res.rung == 0
    assert_valid(free, res.path, (5.5, 11.0), (50.0, 11.0))
