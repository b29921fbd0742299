"""Map formats: every shared real map loads with the sizes and counts its files define, saved maps
load back identical, and malformed files raise MapFormatError."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from cprpn.cli import main as cli_main
from cprpn.errors import ConfigError, MapFormatError
from cprpn.maps import OccupancyGrid, ScenarioRow, load_map, load_scen, save_map
from cprpn.maps.io import load_region_mask, region_mask
from cprpn.maps.forest import random_forest

from conftest import SHARED_MAPS

MAPS = SHARED_MAPS if SHARED_MAPS is not None else Path("/nonexistent/shared/maps")
ROS = ["depot", "tb3_sandbox", "lse_arena", "willow-full"]
MOVINGAI = ["rmtst01", "random-32-32-20", "random-64-64-20"]

# (width, height, resolution, origin) as the maps' README states them
ROS_SIZES = {
    "depot": (604, 307, 0.05, (0.0, 0.0)),
    "tb3_sandbox": (384, 384, 0.05, (-10.0, -10.0)),
    "lse_arena": (80, 60, 0.05, (0.0, 0.0)),
    "willow-full": (584, 526, 0.1, (0.0, 0.0)),
}
MOVINGAI_SIZES = {"rmtst01": (182, 50), "random-32-32-20": (32, 32), "random-64-64-20": (64, 64)}
# (occupied, unknown, free) from the PGM histograms (depot's free_thresh 0.25 makes 205 free)
ROS_COUNTS = {"depot": (5947, 0, 179481), "tb3_sandbox": (870, 138683, 7903),
              "lse_arena": (345, 0, 4455)}

needs_maps = pytest.mark.skipif(not MAPS.is_dir(), reason="shared maps folder not present")


def read_pgm(path: Path) -> np.ndarray:
    """Independent binary PGM (P5, 8-bit) reader: header tokens with # comments, then bytes."""
    data = path.read_bytes()
    tokens, i = [], 0
    while len(tokens) < 4:
        while data[i:i + 1].isspace():
            i += 1
        if data[i:i + 1] == b"#":
            i = data.index(b"\n", i) + 1
            continue
        j = i
        while not data[j:j + 1].isspace():
            j += 1
        tokens.append(data[i:j])
        i = j
    assert tokens[0] == b"P5" and int(tokens[3]) == 255
    w, h = int(tokens[1]), int(tokens[2])
    return np.frombuffer(data[i + 1:i + 1 + w * h], dtype=np.uint8).reshape(h, w)


def expected_ros(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(occupied, unknown) computed straight from the PGM bytes and the YAML thresholds."""
    doc = yaml.safe_load((MAPS / "ros" / f"{name}.yaml").read_text())
    v = read_pgm(MAPS / "ros" / doc["image"]).astype(float)
    p = v / 255 if doc["negate"] else (255 - v) / 255
    occ = p >= doc["occupied_thresh"]
    free = ~occ & (p <= doc["free_thresh"])
    return occ, ~(occ | free)


# ------------------------------------------------------------------------------ real maps

@needs_maps
@pytest.mark.parametrize("name", ROS)
def test_ros_maps_match_their_files(name):
    grid = load_map(MAPS / "ros" / f"{name}.yaml")
    w, h, res, origin = ROS_SIZES[name]
    assert grid.shape == (h, w) and (grid.width, grid.height) == (w, h)
    assert grid.resolution == res and grid.origin == origin
    occ, unknown = expected_ros(name)
    np.testing.assert_array_equal(grid.meta["unknown"], unknown)
    np.testing.assert_array_equal(grid.occupied, occ | unknown)
    assert grid.meta["format"] == "ros" and grid.meta["yaw"] == 0.0
    assert grid.meta["source"] == str(MAPS / "ros" / f"{name}.yaml")
    if name in ROS_COUNTS:
        n_occ, n_unk, n_free = ROS_COUNTS[name]
        assert int(occ.sum()) == n_occ and int(unknown.sum()) == n_unk
        assert int(grid.free.sum()) == n_free
    # unknown cells become free on request; known cells do not change
    open_grid = load_map(MAPS / "ros" / f"{name}.yaml", unknown_occupied=False)
    np.testing.assert_array_equal(open_grid.occupied, occ)


@needs_maps
def test_willow_has_all_three_classes():
    occ, unknown = expected_ros("willow-full")
    grid = load_map(MAPS / "ros" / "willow-full.yaml")
    assert occ.sum() > 1000 and unknown.sum() > 1000 and grid.free.sum() > 1000


@needs_maps
def test_ros_pgm_loads_as_plain_image():
    # a bare PGM uses the default thresholds 0.65 / 0.196 and 0.05 m/px
    grid = load_map(MAPS / "ros" / "tb3_sandbox.pgm")
    occ, unknown = expected_ros("tb3_sandbox")  # same thresholds as its YAML
    np.testing.assert_array_equal(grid.occupied, occ | unknown)
    assert grid.resolution == 0.05 and grid.origin == (0.0, 0.0) and grid.meta["format"] == "image"
    depot = load_map(MAPS / "ros" / "depot.pgm")  # 205 is unknown at free_thresh 0.196
    assert int(depot.meta["unknown"].sum()) == 8894
    assert load_map(MAPS / "ros" / "depot.pgm", resolution=0.1).resolution == 0.1


@needs_maps
@pytest.mark.parametrize("name", MOVINGAI)
def test_movingai_maps_match_their_files(name):
    path = MAPS / "movingai" / f"{name}.map"
    lines = path.read_text().splitlines()
    assert lines[0] == "type octile" and lines[3] == "map"
    rows = lines[4:]
    expected = np.array([[ch not in ".GS" for ch in row] for row in rows])
    grid = load_map(path)
    w, h = MOVINGAI_SIZES[name]
    assert grid.shape == (h, w) == expected.shape
    np.testing.assert_array_equal(grid.occupied, expected)
    assert grid.resolution == 1.0 and not grid.meta["unknown"].any()
    assert grid.meta["format"] == "movingai" and grid.meta["type"] == "octile"
    assert 0 < grid.free.sum() < grid.free.size
    assert load_map(path, resolution=0.25).resolution == 0.25


@needs_maps
def test_scen_matches_its_map():
    path = MAPS / "movingai" / "rmtst01.map.scen"
    raw = [line.split("\t") for line in path.read_text().splitlines()[1:] if line.strip()]
    rows = load_scen(path)
    assert len(rows) == len(raw) == 470
    assert rows[0] == ScenarioRow(0, "rmtst01.map", 182, 50, (1.0, 23.0), (3.0, 22.0), 2.41421)
    assert rows[-1] == ScenarioRow(46, "rmtst01.map", 182, 50, (176.0, 22.0), (1.0, 23.0), 184.142)
    n_unreachable = sum(float(r[8]) == 0 and r[4:6] != r[6:8] for r in raw)
    assert n_unreachable == 2 == sum(not r.reachable for r in rows)
    assert [r.bucket for r in rows] == sorted(r.bucket for r in rows)
    free = load_map(MAPS / "movingai" / "rmtst01.map").free
    for r in rows:
        assert (r.width, r.height) == (free.shape[1], free.shape[0])
        if r.reachable:  # x is the column, y the row
            assert free[int(r.start[1]), int(r.start[0])] and free[int(r.goal[1]), int(r.goal[0])]


def test_scenario_reachable_property():
    row = ScenarioRow(0, "m", 4, 4, (1.0, 1.0), (2.0, 2.0), 0.0)
    assert not row.reachable
    assert ScenarioRow(0, "m", 4, 4, (1.0, 1.0), (1.0, 1.0), 0.0).reachable
    assert ScenarioRow(0, "m", 4, 4, (1.0, 1.0), (2.0, 2.0), 1.41421).reachable


# ------------------------------------------------------------------------------ round trips

def _all_grids() -> list[tuple[str, OccupancyGrid]]:
    grids = [("forest", random_forest(3, "dense", size_px=96))]
    if MAPS.is_dir():
        grids += [(n, load_map(MAPS / "ros" / f"{n}.yaml")) for n in ROS]
        grids += [(n, load_map(MAPS / "movingai" / f"{n}.map")) for n in MOVINGAI]
    return grids


@pytest.mark.parametrize("ext", [".yaml", ".png", ".pgm", ".npy", ".map"])
def test_save_load_round_trip_every_map(tmp_path, ext):
    for name, grid in _all_grids():
        out = save_map(grid, tmp_path / f"{name}{ext}")
        assert out == tmp_path / f"{name}{ext}"
        back = load_map(out)
        np.testing.assert_array_equal(back.occupied, grid.occupied, err_msg=f"{name}{ext}")
        if ext in (".yaml", ".png", ".pgm"):  # pictures keep the unknown cells
            np.testing.assert_array_equal(back.meta["unknown"], grid.meta["unknown"])
        if ext == ".yaml":
            assert back.resolution == grid.resolution and back.origin == grid.origin
            assert back.meta["yaw"] == grid.meta["yaw"]
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_save_yaml_writes_map_server_files(tmp_path):
    grid = OccupancyGrid(np.eye(5, 7, dtype=bool), 0.025, (-1.5, 2.25), {"yaw": 0.5})
    save_map(grid, tmp_path / "m.yaml")
    doc = yaml.safe_load((tmp_path / "m.yaml").read_text())
    assert doc == {"image": "m.pgm", "mode": "trinary", "resolution": 0.025,
                   "origin": [-1.5, 2.25, 0.5], "negate": 0, "occupied_thresh": 0.65,
                   "free_thresh": 0.196}
    img = np.asarray(Image.open(tmp_path / "m.pgm"))
    np.testing.assert_array_equal(img, np.where(np.eye(5, 7, dtype=bool), 0, 254))
    with pytest.raises(MapFormatError, match="rotated"):  # written as the grid says, refused on load
        load_map(tmp_path / "m.yaml")
    umask = os.umask(0)
    os.umask(umask)
    for f in ("m.yaml", "m.pgm"):  # the usual permissions, not a private temp file's 0o600
        assert os.stat(tmp_path / f).st_mode & 0o777 == 0o666 & ~umask


def test_save_keeps_unknown_as_205_only_where_occupied(tmp_path):
    occ = np.array([[1, 1, 0, 0]], bool)
    unknown = np.array([[0, 1, 1, 0]], bool)  # cell 2: unknown but treated free by the caller
    save_map(OccupancyGrid(occ, meta={"unknown": unknown}), tmp_path / "u.png")
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "u.png")), [[0, 205, 254, 254]])
    back = load_map(tmp_path / "u.png")
    np.testing.assert_array_equal(back.occupied, occ)
    np.testing.assert_array_equal(back.meta["unknown"], [[0, 1, 0, 0]])


def test_save_is_atomic_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "m.npy"
    save_map(OccupancyGrid(np.zeros((3, 3), bool)), target)
    before = target.read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "save", boom)
    with pytest.raises(RuntimeError):
        save_map(OccupancyGrid(np.ones((3, 3), bool)), target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npy"]


def test_save_errors(tmp_path):
    grid = OccupancyGrid(np.zeros((3, 3), bool))
    with pytest.raises(MapFormatError, match="cannot save"):
        save_map(grid, tmp_path / "m.tiff")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(MapFormatError, match="cannot write"):
        save_map(grid, tmp_path / "afile" / "m.png")


# ------------------------------------------------------------------------------ synthetic ROS

def _write_yaml(tmp_path: Path, grey, name="m", **keys) -> Path:
    arr = np.asarray(grey, dtype=np.uint8)
    Image.fromarray(arr).save(tmp_path / f"{name}.pgm")
    doc = {"image": f"{name}.pgm", "resolution": 0.1, "origin": [1.0, -2.0, 0.0], **keys}
    (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(doc))
    return tmp_path / f"{name}.yaml"


GREYS = [[0, 50, 89, 90, 150, 204, 205, 206, 254, 255]]
# p = (255 - v)/255: 1, .80, .651, .647, .41, .2, .196, .192, .004, 0


def test_trinary_thresholds(tmp_path):
    g = load_map(_write_yaml(tmp_path, GREYS, occupied_thresh=0.65, free_thresh=0.196))
    np.testing.assert_array_equal(g.meta["unknown"][0], [0, 0, 0, 1, 1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(g.occupied[0], [1, 1, 1, 1, 1, 1, 1, 0, 0, 0])
    g = load_map(tmp_path / "m.yaml", unknown_occupied=False)
    np.testing.assert_array_equal(g.occupied[0], [1, 1, 1, 0, 0, 0, 0, 0, 0, 0])
    assert g.resolution == 0.1 and g.origin == (1.0, -2.0) and g.meta["mode"] == "trinary"
    # keyword overrides win over the file
    g = load_map(tmp_path / "m.yaml", occupied_thresh=0.5, free_thresh=0.3, unknown_occupied=False)
    np.testing.assert_array_equal(g.occupied[0], [1, 1, 1, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(g.meta["unknown"][0], [0, 0, 0, 0, 1, 0, 0, 0, 0, 0])
    assert load_map(tmp_path / "m.yaml", resolution=0.5).resolution == 0.5


def test_missing_thresholds_default_and_yaw_recorded(tmp_path):
    g = load_map(_write_yaml(tmp_path, GREYS, origin=[0.5, 0.5, 0.0]))
    assert g.meta["occupied_thresh"] == 0.65 and g.meta["free_thresh"] == 0.196
    assert g.meta["yaw"] == 0.0 and g.origin == (0.5, 0.5) and not g.meta["negate"]
    with pytest.raises(MapFormatError, match="rotated"):  # a yaw is refused, never ignored
        load_map(_write_yaml(tmp_path, GREYS, origin=[0.5, 0.5, 1.25]))


def test_negate(tmp_path):
    g = load_map(_write_yaml(tmp_path, GREYS, negate=1), unknown_occupied=False)
    # p = v / 255: 0 .. 1; occupied from 166 up, free up to 49
    np.testing.assert_array_equal(g.occupied[0], [0, 0, 0, 0, 0, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(g.meta["unknown"][0], [0, 1, 1, 1, 1, 0, 0, 0, 0, 0])
    plain = load_map(tmp_path / "m.pgm", negate=True, unknown_occupied=False)
    np.testing.assert_array_equal(plain.occupied, g.occupied)
    # negate: false given by the caller overrides the file's 1
    assert load_map(tmp_path / "m.yaml", negate=False).occupied[0, 0]


def test_scale_mode_alpha_is_unknown(tmp_path):
    rgba = np.zeros((1, 4, 4), np.uint8)
    rgba[0, :, :3] = [[0, 0, 0], [254, 254, 254], [254, 254, 254], [150, 150, 150]]
    rgba[0, :, 3] = [255, 255, 0, 255]
    Image.fromarray(rgba).save(tmp_path / "s.png")
    (tmp_path / "s.yaml").write_text("image: s.png\nmode: scale\nresolution: 0.05\n"
                                     "origin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
                                     "free_thresh: 0.196\n")
    g = load_map(tmp_path / "s.yaml", unknown_occupied=False)
    np.testing.assert_array_equal(g.meta["unknown"][0], [0, 0, 1, 1])
    np.testing.assert_array_equal(g.occupied[0], [1, 0, 0, 0])
    # trinary ignores alpha
    (tmp_path / "t.yaml").write_text((tmp_path / "s.yaml").read_text().replace("scale", "trinary"))
    np.testing.assert_array_equal(load_map(tmp_path / "t.yaml").meta["unknown"][0], [0, 0, 0, 1])
    np.testing.assert_array_equal(load_map(tmp_path / "s.png").meta["unknown"][0], [0, 0, 0, 1])


def test_raw_mode(tmp_path):
    path = _write_yaml(tmp_path, [[0, 10, 19, 20, 50, 65, 100, 101, 255]], mode="raw",
                       occupied_thresh=0.65, free_thresh=0.196, negate=0)
    g = load_map(path, unknown_occupied=False)
    np.testing.assert_array_equal(g.occupied[0], [0, 0, 0, 0, 0, 1, 1, 0, 0])
    np.testing.assert_array_equal(g.meta["unknown"][0], [0, 0, 0, 1, 1, 0, 0, 1, 1])


def test_colour_image_is_mean_of_rgb(tmp_path):
    rgb = np.array([[[255, 255, 0], [0, 0, 255], [254, 254, 254]]], np.uint8)  # means 170, 85, 254
    Image.fromarray(rgb).save(tmp_path / "c.png")
    g = load_map(tmp_path / "c.png", unknown_occupied=False)
    np.testing.assert_array_equal(g.occupied[0], [0, 1, 0])  # p = .33 unknown, .67 occupied
    np.testing.assert_array_equal(g.meta["unknown"][0], [1, 0, 0])
    Image.fromarray(np.array([[0, 254], [254, 0]], np.uint8)).save(tmp_path / "b.bmp")
    np.testing.assert_array_equal(load_map(tmp_path / "b.bmp").occupied, np.eye(2, dtype=bool))


def test_image_path_absolute_in_yaml(tmp_path):
    (tmp_path / "sub").mkdir()
    Image.fromarray(np.array([[0, 254]], np.uint8)).save(tmp_path / "sub" / "x.pgm")
    (tmp_path / "a.yaml").write_text(f"image: {tmp_path / 'sub' / 'x.pgm'}\nresolution: 1\n"
                                     "origin: [0, 0, 0]\n")
    np.testing.assert_array_equal(load_map(tmp_path / "a.yaml").occupied, [[True, False]])


# ------------------------------------------------------------------------------ .npy

def test_npy_variants(tmp_path):
    cases = {
        "b": (np.array([[True, False]]), [[1, 0]], [[0, 0]]),
        "i01": (np.array([[1, 0]], np.int64), [[1, 0]], [[0, 0]]),
        "ros": (np.array([[100, 0, -1, 50, 70]], np.int8), [[1, 0, 0, 0, 1]], [[0, 0, 1, 1, 0]]),
        "f": (np.array([[0.5, 0.49, np.nan, 1.0]]), [[1, 0, 0, 1]], [[0, 0, 1, 0]]),
    }
    for name, (arr, occ, unk) in cases.items():
        np.save(tmp_path / f"{name}.npy", arr)
        g = load_map(tmp_path / f"{name}.npy", unknown_occupied=False)
        np.testing.assert_array_equal(g.occupied, np.array(occ, bool), err_msg=name)
        np.testing.assert_array_equal(g.meta["unknown"], np.array(unk, bool), err_msg=name)
        assert g.resolution == 0.05 and g.meta["format"] == "npy"
    # ties: p == occupied_thresh is occupied, p == free_thresh is free (README semantics)
    g = load_map(tmp_path / "f.npy", occupied_thresh=1.0, free_thresh=0.49, unknown_occupied=False)
    np.testing.assert_array_equal(g.meta["unknown"], [[1, 0, 1, 0]])
    np.testing.assert_array_equal(g.occupied, [[0, 0, 0, 1]])


# ------------------------------------------------------------------------------ malformed input

def _bad_yaml_cases(tmp_path: Path) -> dict[str, tuple[str, str]]:
    Image.fromarray(np.array([[0, 254]], np.uint8)).save(tmp_path / "ok.pgm")
    base = "image: ok.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
    return {
        "no_image": ("resolution: 0.05\norigin: [0, 0, 0]\n", "missing required key 'image'"),
        "no_res": ("image: ok.pgm\norigin: [0, 0, 0]\n", "'resolution'"),
        "no_origin": ("image: ok.pgm\nresolution: 0.05\n", "'origin'"),
        "bad_res": (base.replace("0.05", "-1"), "resolution must be a positive"),
        "str_res": (base.replace("0.05", "abc"), "resolution must be a number"),
        "bad_origin": (base.replace("[0, 0, 0]", "[0, x]"), "origin"),
        "short_origin": (base.replace("[0, 0, 0]", "[0]"), "origin"),
        "bad_mode": (base + "mode: fancy\n", "mode"),
        "bad_negate": (base + "negate: maybe\n", "negate"),
        "thresh_order": (base + "occupied_thresh: 0.2\nfree_thresh: 0.5\n", "free_thresh"),
        "thresh_range": (base + "occupied_thresh: 1.5\n", r"\[0, 1\]"),
        "thresh_str": (base + "free_thresh: low\n", "free_thresh must be a number"),
        "no_pgm": (base.replace("ok.pgm", "gone.pgm"), "no such image"),
        "not_mapping": ("- 1\n- 2\n", "mapping"),
        "syntax": ("image: [unclosed\n", "not valid YAML"),
        "garbage_img": (base.replace("ok.pgm", "junk.png"), "unreadable image"),
    }


def test_malformed_yaml_raises_map_format_error(tmp_path):
    (tmp_path / "junk.png").write_bytes(b"this is not a png at all")
    for name, (text, pattern) in _bad_yaml_cases(tmp_path).items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        with pytest.raises(MapFormatError, match=pattern) as e:
            load_map(path)
        assert str(path) in str(e.value), name


def test_bad_threshold_overrides(tmp_path):
    Image.fromarray(np.array([[0, 254]], np.uint8)).save(tmp_path / "ok.png")
    with pytest.raises(MapFormatError, match="free_thresh"):
        load_map(tmp_path / "ok.png", occupied_thresh=0.1, free_thresh=0.3)
    with pytest.raises(MapFormatError, match="resolution"):
        load_map(tmp_path / "ok.png", resolution=0)


def test_malformed_files(tmp_path):
    cases = {
        "missing.yaml": (None, "no such map file"),
        "missing.png": (None, "no such map file"),
        "junk.pgm": (b"P5\n10 10\n255\nshort", "unreadable image"),
        "junk.jpg": (b"\xff\xd8garbage", "unreadable image"),
        "weird.tiff": (b"", "unsupported map extension"),
        "noheight.map": (b"type octile\nwidth 2\nmap\n..\n..\n", "lacks height"),
        "badkey.map": (b"type octile\ndepth 2\nwidth 2\nmap\n..\n..\n", "bad header"),
        "nomap.map": (b"type octile\nheight 2\nwidth 2\n", "map line"),
        "nonint.map": (b"type octile\nheight two\nwidth 2\nmap\n..\n..\n", "integers"),
        "zero.map": (b"type octile\nheight 0\nwidth 2\nmap\n", "positive"),
        "fewrows.map": (b"type octile\nheight 3\nwidth 2\nmap\n..\n..\n", "height 3 but 2"),
        "longrow.map": (b"type octile\nheight 2\nwidth 2\nmap\n...\n..\n", "row 0 has 3"),
        "binary.map": (b"type octile\nheight 1\nwidth 1\nmap\n\xff\n", "ASCII"),
    }
    for name, (content, pattern) in cases.items():
        path = tmp_path / name
        if content is not None:
            path.write_bytes(content)
        with pytest.raises(MapFormatError, match=pattern) as e:
            load_map(path)
        assert str(path) in str(e.value), name


def test_malformed_npy(tmp_path):
    np.save(tmp_path / "3d.npy", np.zeros((2, 2, 2), bool))
    np.save(tmp_path / "obj.npy", np.array([[None, 1]], dtype=object), allow_pickle=True)
    np.save(tmp_path / "ints.npy", np.array([[0, 255]], np.int32))
    np.save(tmp_path / "floats.npy", np.array([[0.0, 1.5]]))
    np.save(tmp_path / "inf.npy", np.array([[0.0, np.inf]]))
    np.save(tmp_path / "str.npy", np.array([["a", "b"]]))
    (tmp_path / "trunc.npy").write_bytes(b"\x93NUMPY garbage")
    for name, pattern in {"3d": "2-D", "obj": "readable", "ints": "-1, 100", "floats": r"\[0, 1\]",
                          "inf": r"\[0, 1\]", "str": "dtype", "trunc": "readable"}.items():
        with pytest.raises(MapFormatError, match=pattern):
            load_map(tmp_path / f"{name}.npy")


def test_options_that_do_not_apply(tmp_path):
    (tmp_path / "m.map").write_text("type octile\nheight 1\nwidth 2\nmap\n.@\n")
    with pytest.raises(ConfigError, match="negate"):
        load_map(tmp_path / "m.map", negate=True)
    with pytest.raises(ConfigError, match="occupied_thresh"):
        load_map(tmp_path / "m.map", occupied_thresh=0.5)
    np.save(tmp_path / "a.npy", np.zeros((2, 2), bool))
    with pytest.raises(ConfigError, match="negate"):
        load_map(tmp_path / "a.npy", negate=False)


def test_movingai_tolerates_crlf_and_trailing_blank_lines(tmp_path):
    (tmp_path / "c.map").write_bytes(b"type octile\r\nheight 2\r\nwidth 3\r\nmap\r\n.GS\r\n@TW\r\n\r\n")
    np.testing.assert_array_equal(load_map(tmp_path / "c.map").occupied, [[0, 0, 0], [1, 1, 1]])


def test_malformed_scen(tmp_path):
    good = "version 1\n0\tm.map\t4\t4\t0\t0\t3\t3\t4.24264\n"
    (tmp_path / "ok.scen").write_text(good)
    assert load_scen(tmp_path / "ok.scen")[0].goal == (3.0, 3.0)
    (tmp_path / "sp.scen").write_text("version 1.0\n0 my map.map 4 4 0 0 3 3 4.24264\n")
    assert load_scen(tmp_path / "sp.scen")[0].map_name == "my map.map"
    cases = {
        "nover": ("0\tm.map\t4\t4\t0\t0\t3\t3\t4\n", "version 1"),
        "v2": ("version 2\n", "unsupported scenario version"),
        "empty": ("", "version 1"),
        "short": ("version 1\n0\tm.map\t4\t4\t0\t0\t3\n", "expected 9 fields"),
        "nonnum": ("version 1\n0\tm.map\t4\t4\tx\t0\t3\t3\t4\n", "non-numeric"),
        "outside": ("version 1\n0\tm.map\t4\t4\t0\t0\t4\t3\t4\n", "outside"),
        "neglen": ("version 1\n0\tm.map\t4\t4\t0\t0\t3\t3\t-1\n", "optimal length"),
    }
    for name, (text, pattern) in cases.items():
        (tmp_path / f"{name}.scen").write_text(text)
        with pytest.raises(MapFormatError, match=pattern) as e:
            load_scen(tmp_path / f"{name}.scen")
        assert str(tmp_path / f"{name}.scen") in str(e.value)
    with pytest.raises(MapFormatError, match="no such"):
        load_scen(tmp_path / "gone.scen")


# ------------------------------------------------------------------- Moving AI header, folders

def test_movingai_header_without_type_line(tmp_path):
    (tmp_path / "notype.map").write_text("height 2\nwidth 3\nmap\n.@.\n...\n")
    g = load_map(tmp_path / "notype.map")
    assert g.shape == (2, 3) and g.occupied.sum() == 1 and g.meta["type"] == "octile"


@pytest.mark.skipif(not (SHARED_MAPS / "movingai-dev" / "lak503d.map").is_file(),
                    reason="shared maps not found")
def test_every_movingai_dev_map_loads():
    # lak503d.map has no 'type' line, as some published maps; the bench's real suite walks all
    for path in sorted((SHARED_MAPS / "movingai-dev").glob("*.map")):
        g = load_map(path)
        assert g.free.any(), path.name
    assert load_map(SHARED_MAPS / "movingai-dev" / "lak503d.map").shape == (194, 194)


def test_folder_is_not_a_map(tmp_path):
    for d in (tmp_path, tmp_path / "maps.yaml"):
        d.mkdir(exist_ok=True)
        with pytest.raises(MapFormatError, match="is a folder"):
            load_map(d)


# ------------------------------------------------------------------------------ region masks

def test_region_mask_rule(tmp_path):
    a = np.array([[0.0, 0.49, 0.5, 1.0, np.nan]])
    assert region_mask(a).tolist() == [[False, False, True, True, False]]  # floats: >= 0.5
    assert region_mask(np.array([[0, 1, 2, 255]], np.uint8)).tolist() == [[False, True, True, True]]
    assert region_mask(np.array([[True, False]])).tolist() == [[True, False]]
    with pytest.raises(ConfigError, match="shape"):
        region_mask(np.zeros((2, 2)), (3, 3))
    with pytest.raises(ConfigError, match="dtype"):
        region_mask(np.array([["a"]]))


def test_load_region_mask_files(tmp_path):
    grey = np.array([[0, 127, 128, 255]], np.uint8)
    Image.fromarray(grey).save(tmp_path / "g.png")
    assert load_region_mask(tmp_path / "g.png", (1, 4)).tolist() == [[False, False, True, True]]
    Image.fromarray(np.stack([grey] * 3, axis=-1)).save(tmp_path / "rgb.png")
    assert load_region_mask(tmp_path / "rgb.png").tolist() == [[False, False, True, True]]
    Image.fromarray(np.array([[0, 1]], np.uint8)).save(tmp_path / "dim.png")
    with pytest.raises(MapFormatError, match="white"):  # a 0/1 mask saved as 8-bit: refused
        load_region_mask(tmp_path / "dim.png")
    Image.fromarray(np.zeros((2, 2), np.uint8)).save(tmp_path / "empty.png")
    assert not load_region_mask(tmp_path / "empty.png").any()
    np.save(tmp_path / "p.npy", np.array([[0.2, 0.7]], np.float32))
    assert load_region_mask(tmp_path / "p.npy").tolist() == [[False, True]]
    with pytest.raises(ConfigError, match="shape"):
        load_region_mask(tmp_path / "p.npy", (2, 2))
    with pytest.raises(MapFormatError, match="does not exist"):
        load_region_mask(tmp_path / "gone.npy")
    with pytest.raises(MapFormatError, match="folder"):
        load_region_mask(tmp_path)
    (tmp_path / "junk.png").write_bytes(b"junk")
    with pytest.raises(MapFormatError, match="unreadable"):
        load_region_mask(tmp_path / "junk.png")


# ------------------------------------------------------------------------------ CLI inflate

def test_cli_inflate(tmp_path, capsys):
    occ = np.zeros((9, 9), bool)
    occ[4, 4] = True
    save_map(OccupancyGrid(occ, 0.1, (2.0, 3.0)), tmp_path / "in.yaml")
    rc = cli_main(["inflate", "--map", str(tmp_path / "in.yaml"), "--radius-m", "0.2",
                   "--out", str(tmp_path / "out.yaml")])
    assert rc == 0
    out = load_map(tmp_path / "out.yaml")
    assert out.resolution == 0.1 and out.origin == (2.0, 3.0)
    assert int(out.occupied.sum()) == 13  # disk of radius 2 px: 13 cells
    assert "in.yaml" in capsys.readouterr().out
    rc = cli_main(["inflate", "--map", str(tmp_path / "nope.yaml"), "--radius-m", "0.2",
                   "--out", str(tmp_path / "o.png")])
    assert rc == 1 and "no such map file" in capsys.readouterr().err


# ------------------------------------------------------------------------------ issue 19

def _ros_yaml(tmp_path, origin) -> Path:
    save_map(OccupancyGrid(np.zeros((8, 8), bool), 0.05, (0.0, 0.0)), tmp_path / "m.yaml")
    doc = yaml.safe_load((tmp_path / "m.yaml").read_text())
    doc["origin"] = origin
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(doc))
    return tmp_path / "m.yaml"


def test_rotated_origin_is_refused_everywhere(tmp_path, capsys):
    path = _ros_yaml(tmp_path, [1.0, 2.0, 0.3])
    with pytest.raises(MapFormatError, match=r"rotated \(yaw 0.3 rad\)"):
        load_map(path)
    assert load_map(_ros_yaml(tmp_path, [1.0, 2.0, 0.0])).origin == (1.0, 2.0)
    assert load_map(_ros_yaml(tmp_path, [1.0, 2.0, 1e-9])).meta["yaw"] == pytest.approx(0.0, abs=1e-8)
    path = _ros_yaml(tmp_path, [1.0, 2.0, -1.57])
    # the CLI refuses it with one line before planning, like every other bad map
    assert cli_main(["plan", "--map", str(path), "--start", "1,1", "--goal", "6,6",
                     "--planner", "astar", "--robot-radius-m", "0"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "rotated" in err and "Traceback" not in err


def test_nan_filled_npy_is_refused_not_a_wall(tmp_path):
    np.save(tmp_path / "nan.npy", np.full((6, 6), np.nan))
    with pytest.raises(MapFormatError, match="NaN"):
        load_map(tmp_path / "nan.npy")
    some = np.zeros((6, 6))
    some[0, 0] = np.nan  # one unknown cell is still a map
    grid = load_map(_save(tmp_path / "some.npy", some))
    assert grid.meta["unknown"].sum() == 1 and grid.occupied.sum() == 1


def _save(path: Path, a: np.ndarray) -> Path:
    np.save(path, a)
    return path


def test_default_resolution_has_one_home():
    from cprpn.maps import forest, grid, io

    assert io.DEFAULT_IMAGE_RESOLUTION is grid.DEFAULT_RESOLUTION_M
    assert forest.RESOLUTION_M is grid.DEFAULT_RESOLUTION_M
    assert grid.OccupancyGrid(np.zeros((2, 2), bool)).resolution == grid.DEFAULT_RESOLUTION_M
