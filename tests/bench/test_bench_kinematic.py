"""``cprpn bench --robot car`` (cprpn.bench.kinematic, issue 20): seeded pose queries that keep
their clearance, records every path through the independent validator, resumes, and refuses
point-robot methods with one line."""
from __future__ import annotations

import json
import math

import pytest

from cprpn.bench import kinematic as K
from cprpn.cli import main
from cprpn.kinematics.collision import footprint_shape_px, grown_footprint_hits
from cprpn.kinematics.robot import robot_from_options
from cprpn.maps.forest import RESOLUTION_M

CAR = robot_from_options("car", 0.3, (0.3, 0.2))


def test_queries_are_seeded_and_keep_their_clearance():
    a = K.make_queries("sparse", 3, CAR, size_px=96)
    b = K.make_queries("sparse", 3, CAR, size_px=96)
    assert a == b and len(a) == 3
    shape = footprint_shape_px(CAR.footprint, RESOLUTION_M)
    for q in a:
        free = K._grid(q).free
        assert math.dist(q.start[:2], q.goal[:2]) >= 96 / 4
        for x, y, th in (q.start, q.goal):
            assert not grown_footprint_hits(free, shape, x, y, th, K.POSE_CLEARANCE_M / RESOLUTION_M)


def test_bench_records_validated_paths_and_resumes(tmp_path, capsys):
    out = tmp_path / "kb"
    argv = ["bench", "--robot", "car", "--turning-radius", "0.3", "--footprint", "0.3,0.2", "--suite", "sparse",
            "--n", "2", "--size", "96", "--methods", "hybrid-astar", "--time-limit", "5", "--out", str(out), "-q"]
    assert main(argv) == 0
    recs = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(recs) == 2 and {r["method"] for r in recs} == {"hybrid-astar"}
    for r in recs:
        assert r["status"] != "ok" or (r["valid"] and r["length_px"] > 0 and r["cusps"] >= 0)
    assert any(r["status"] == "ok" for r in recs)
    summary = (out / "summary.md").read_text()
    assert "| hybrid-astar | " in summary and '"model": "car"' in summary
    assert main([*argv, "--resume"]) == 0  # nothing left to do: the records stay as they are
    assert len((out / "results.jsonl").read_text().splitlines()) == 2


@pytest.mark.parametrize("extra, says", [(["--methods", "astar"], "plan for a point robot"),
                                         (["--footprint", "0.3"], "--footprint must be L,W")])
def test_bad_kinematic_bench_options_are_one_line(tmp_path, capsys, extra, says):
    assert main(["bench", "--robot", "car", "--out", str(tmp_path / "kb"), "--n", "1", *extra]) != 0
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1, err


def test_sampling_methods_race_to_the_hybrid_astar_length(tmp_path):
    text = K.run(tmp_path / "race", ["sparse"], 1, CAR, ["rs-rrtstar", "hybrid-astar"], 5.0, size_px=96,
                 sampling_limit_s=1.0, verbose=False)
    recs = {r["method"]: r for r in K._read(tmp_path / "race" / "results.jsonl")}
    ref = recs["hybrid-astar"]
    assert ref["status"] == "ok"  # the reference ran first although listed second
    race = recs["rs-rrtstar"]
    assert race["target_px"] == pytest.approx(K.TARGET_RATIO * ref["length_px"]) and race["limit_s"] == 1.0
    if race["time_to_target_s"] is not None:
        assert race["length_px"] <= race["target_px"] + 1e-6 and race["valid"]
    assert "OMPL race to 1.05 x" in text and "| rs-rrtstar |" in text


def test_the_ros_suite_poses_queries_on_every_shared_ros_map():
    from cprpn.bench.suites import default_maps_dir

    root = default_maps_dir()
    if root is None or not sorted((root / "ros").glob("*.yaml")):
        pytest.skip("shared maps not found")
    maps = sorted((root / "ros").glob("*.yaml"))
    qs = K.make_queries("ros", len(maps), CAR)
    assert {q.map_path.rsplit("/", 1)[1] for q in qs} <= {str(p.name) for p in maps} and len(qs) >= len(maps) - 1
    assert qs == K.make_queries("ros", len(maps), CAR)
    grid = K._grid(qs[0])
    assert grid.free[int(qs[0].start[1]), int(qs[0].start[0])]


def test_time_vs_size_figure(tmp_path):
    recs = [{"method": m, "suite": f"large-{n}", "size_px": n, "status": "ok", "time_s": t}
            for m, k in (("hybrid-astar", 1.0), ("cprpn-hybrid", 0.5)) for n, t in ((480, 0.05 * k), (960, 0.2 * k))]
    path = K.plot_time_vs_size(recs, tmp_path / "t.png")
    assert path.stat().st_size > 5_000
