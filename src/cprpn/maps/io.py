"""Map files in and out: ROS map_server YAML, plain images, NumPy arrays, Moving AI grids and
scenarios.

Everything loads into one :class:`~cprpn.maps.grid.OccupancyGrid`; cells that a file marks as
unknown are occupied by default (a planner must not drive through what nobody has seen) and the
unknown mask is kept in ``grid.meta["unknown"]`` so callers can tell them apart.

Occupancy from a grey value ``v`` (0..255) follows ROS map_server: ``p = (255 - v) / 255``
(``v / 255`` when ``negate``); ``p >= occupied_thresh`` is occupied, else ``p <= free_thresh`` is
free, anything between is unknown. map_server itself compares strictly; the two only differ when a
grey value lands exactly on a threshold, which no integer grey value does for the usual
0.65 / 0.196 / 0.25. Modes (the YAML ``mode`` key):

- ``trinary`` (default): as above.
- ``scale``: as above, and any pixel that is not fully opaque is unknown (nav2 semantics).
- ``raw``: the grey value is an occupancy percentage: 0..100 is thresholded as ``p = v / 100``,
  above 100 (255 in ROS files) is unknown; ``negate`` does not apply (nav2 semantics).

In every mode a value between the thresholds is "unknown": neither confidently free nor occupied.
Colour images become grey as the mean of R, G and B (what map_server does, not luminance).

Region masks (a corridor to plan in, :func:`region_mask` / :func:`load_region_mask`) follow one
rule everywhere: a cell is in the region when its value is at least half of full scale, the same
``>=`` convention as the corridor cut-off: bool True; integers nonzero (0/1 masks); floats
(probabilities) ``>= 0.5``, NaN outside; pictures grey ``>= 128`` (white is region). A picture
whose brightest pixel is 1..127 (a 0/1 mask saved as an 8-bit image, which looks black) is
refused rather than read as an empty region.
"""
from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import IO

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from cprpn.errors import ConfigError, MapFormatError
from cprpn.fsutil import atomic_open
from cprpn.maps.grid import DEFAULT_RESOLUTION_M, OccupancyGrid
from cprpn.maps.movingai import (DEFAULT_MOVINGAI_RESOLUTION, MOVINGAI_FREE, ScenarioRow,  # noqa: F401
                                 _load_movingai, load_scen)  # re-exported: io is the formats' front door

DEFAULT_OCCUPIED_THRESH = 0.65
DEFAULT_FREE_THRESH = 0.196
DEFAULT_IMAGE_RESOLUTION = DEFAULT_RESOLUTION_M  # m/px for a bare image or array (maps.grid's)
NPY_PROBABILITY_THRESH = 0.5      # float .npy: p >= 0.5 occupied, else free
YAW_TOLERANCE_RAD = 1e-6          # a map origin rotated by more than this is refused

IMAGE_EXTENSIONS = (".pgm", ".png", ".jpg", ".jpeg", ".bmp")
YAML_EXTENSIONS = (".yaml", ".yml")
MODES = ("trinary", "scale", "raw")
REGION_CUTOFF = 0.5               # region masks: float value >= 0.5 is region ...
REGION_MIN_GREY = 128             # ... and in pictures grey >= 128 (half of full scale)

# Grey values written by save_map (the values map_saver writes).
OCCUPIED_GREY, UNKNOWN_GREY, FREE_GREY = 0, 205, 254


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------

def load_map(path: str | os.PathLike, *, unknown_occupied: bool = True,
             occupied_thresh: float | None = None, free_thresh: float | None = None,
             negate: bool | None = None, resolution: float | None = None) -> OccupancyGrid:
    """Load any supported map file, chosen by extension.

    - ``.yaml``/``.yml``: ROS map_server (image relative to the YAML, resolution, origin
      [x, y, yaw], negate, occupied_thresh, free_thresh, mode). A rotated origin (yaw not 0) is
      refused with MapFormatError (:func:`check_origin_yaw`): the grid is axis-aligned, and
      planning with the yaw ignored would put every metre coordinate in the wrong place.
    - ``.pgm``/``.png``/``.jpg``/``.jpeg``/``.bmp``: a bare image read like a trinary ROS map with
      thresholds 0.65 / 0.196, negate off, resolution 0.05 m/px and origin (0, 0) unless given;
      alpha is ignored.
    - ``.npy``: a 2-D array. bool: True = occupied. Integers only 0/1: 1 = occupied. Other
      integers in [-1, 100] (ROS OccupancyGrid data): -1 unknown, else a percentage thresholded
      with 0.65 / 0.196. Floats in [0, 1]: occupancy probability, >= 0.5 occupied, NaN unknown
      (an array with no finite value, all NaN, is refused: it is no map, not a wall).
      Resolution 0.05 m/px unless given.
    - ``.map``: Moving AI grid; ``.``, ``G``, ``S`` are free, every other character is blocked;
      resolution 1.0 unless given.

    Any keyword set to a value overrides what the file says; a keyword that means nothing for the
    format (e.g. ``negate`` for a Moving AI map) raises ConfigError. Unknown cells are occupied
    when ``unknown_occupied`` (default) and free otherwise. Malformed files raise MapFormatError.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if p.is_dir():
        raise MapFormatError(f"{p}: is a folder, not a map file (give one .yaml, "
                             f"{', '.join(IMAGE_EXTENSIONS)}, .npy or .map file in it)")
    if ext in YAML_EXTENSIONS:
        loader = _load_ros_yaml
    elif ext in IMAGE_EXTENSIONS:
        loader = _load_image_map
    elif ext == ".npy":
        loader = _load_npy
        _reject_options(p, "a .npy array", negate=negate)
    elif ext == ".map":
        loader = _load_movingai
        _reject_options(p, "a Moving AI map", negate=negate, occupied_thresh=occupied_thresh,
                        free_thresh=free_thresh)
    else:
        raise MapFormatError(f"{p}: unsupported map extension {p.suffix!r} (use .yaml, .yml, "
                             f"{', '.join(IMAGE_EXTENSIONS)}, .npy or .map)")
    if not p.is_file():
        raise MapFormatError(f"{p}: no such map file")
    if resolution is not None:
        resolution = _positive_float(p, "resolution", resolution)
    known_occ, unknown, res, origin, meta = loader(
        p, occupied_thresh=occupied_thresh, free_thresh=free_thresh, negate=negate,
        resolution=resolution)
    occupied = apply_unknown_policy(known_occ, unknown, unknown_occupied)
    meta = {"source": str(p), "unknown": unknown, "yaw": 0.0, **meta}
    return OccupancyGrid(occupied, res, origin, meta)


def check_origin_yaw(yaw: float, where: str) -> None:
    """MapFormatError unless the map origin's yaw is 0 (within YAW_TOLERANCE_RAD): the one rule
    for rotated maps, for map files and for the ROS node's /map alike."""
    if abs(float(yaw)) > YAW_TOLERANCE_RAD:
        raise MapFormatError(f"{where}: the map origin is rotated (yaw {float(yaw):g} rad); only "
                             f"axis-aligned maps (yaw 0) are supported: rotate the image and set "
                             f"the yaw to 0")


def apply_unknown_policy(known_occupied: np.ndarray, unknown: np.ndarray,
                         unknown_occupied: bool = True) -> np.ndarray:
    """The occupied mask under the unknown-cell policy of every loader (and the ROS node):
    unknown cells are occupied when ``unknown_occupied`` (the default), free otherwise."""
    return known_occupied | unknown if unknown_occupied else known_occupied & ~unknown


def ros_occupancy(values: np.ndarray, occupied_thresh: float | None = None,
                  free_thresh: float | None = None,
                  where: str = "ROS occupancy") -> tuple[np.ndarray, np.ndarray]:
    """(known occupied, unknown) masks from ROS OccupancyGrid cell values (-1 unknown, else an
    occupancy percentage 0..100), thresholded like a map_server YAML (default 0.65 / 0.196).

    One home for the rule, shared by ``.npy`` maps holding ROS data and the ROS node's /map.
    """
    v = np.asarray(values)
    if v.size and (int(v.min()) < -1 or int(v.max()) > 100):
        raise MapFormatError(f"{where}: values must lie in [-1, 100], found "
                             f"{int(v.min())}..{int(v.max())}")
    occ_th, free_th = _thresholds(
        where, DEFAULT_OCCUPIED_THRESH if occupied_thresh is None else occupied_thresh,
        DEFAULT_FREE_THRESH if free_thresh is None else free_thresh)
    return _classify(np.where(v < 0, np.nan, v / 100.0), occ_th, free_th)


def _reject_options(path: Path, what: str, **options: object) -> None:
    given = [k for k, v in options.items() if v is not None]
    if given:
        raise ConfigError(f"{path}: {', '.join(given)} does not apply to {what}")


def _positive_float(path: Path, key: str, value: object) -> float:
    try:
        f = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise MapFormatError(f"{path}: {key} must be a number, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(f) or f <= 0:
        raise MapFormatError(f"{path}: {key} must be a positive number, got {value!r}")
    return f


def _thresholds(path: Path, occupied_thresh: object, free_thresh: object) -> tuple[float, float]:
    vals = []
    for key, v in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        try:
            f = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise MapFormatError(f"{path}: {key} must be a number, got {v!r}") from None
        if isinstance(v, bool) or not 0.0 <= f <= 1.0:
            raise MapFormatError(f"{path}: {key} must lie in [0, 1], got {v!r}")
        vals.append(f)
    occ, free = vals
    if free > occ:
        raise MapFormatError(f"{path}: free_thresh {free} is above occupied_thresh {occ}")
    return occ, free


def _classify(prob: np.ndarray, occ_th: float, free_th: float) -> tuple[np.ndarray, np.ndarray]:
    """(occupied, unknown) from occupancy probabilities; NaN is unknown, occupied wins ties."""
    with np.errstate(invalid="ignore"):
        occupied = prob >= occ_th
        free = ~occupied & (prob <= free_th)
    return occupied, ~(occupied | free)


def _parse_bool(path: Path, key: str, v: object) -> bool:
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)) and v in (0, 1):
        return bool(v)
    if isinstance(v, str) and v.strip().lower() in ("0", "1", "true", "false"):
        return v.strip().lower() in ("1", "true")
    raise MapFormatError(f"{path}: {key} must be 0/1 or true/false, got {v!r}")


def _read_image(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Grey values (H, W) float64 in 0..255 (mean of RGB) and alpha (H, W) uint8 or None."""
    if not path.is_file():
        raise MapFormatError(f"{path}: no such image file")
    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif mode == "1":
                im = im.convert("L")
            elif mode == "PA":
                im = im.convert("RGBA")
            arr = np.asarray(im)
            mode = im.mode
    except (UnidentifiedImageError, Image.DecompressionBombError, OSError, SyntaxError,
            ValueError) as e:
        raise MapFormatError(f"{path}: unreadable image ({e})") from None
    alpha = None
    if mode == "L":
        grey = arr.astype(np.float64)
    elif mode == "LA":
        grey, alpha = arr[..., 0].astype(np.float64), arr[..., 1]
    elif mode in ("RGB", "RGBA"):
        grey = arr[..., :3].astype(np.float64).mean(axis=2)
        alpha = arr[..., 3] if mode == "RGBA" else None
    elif mode.startswith("I;16") or mode == "I":  # 16-bit: Pillow scales PGM maxval to 65535
        grey = np.clip(arr.astype(np.float64), 0, 65535) * (255.0 / 65535.0)
    else:
        raise MapFormatError(f"{path}: unsupported image mode {mode!r}")
    if grey.ndim != 2 or grey.size == 0:
        raise MapFormatError(f"{path}: image has shape {arr.shape}, expected a 2-D picture")
    return grey, alpha


def _image_occupancy(path: Path, mode: str, negate: bool, occ_th: float, free_th: float,
                     use_alpha: bool) -> tuple[np.ndarray, np.ndarray]:
    grey, alpha = _read_image(path)
    if mode == "raw":
        v = np.rint(grey)
        occupied, unknown = _classify(v / 100.0, occ_th, free_th)
        over = v > 100
        return occupied & ~over, unknown | over
    prob = grey / 255.0 if negate else (255.0 - grey) / 255.0
    occupied, unknown = _classify(prob, occ_th, free_th)
    if mode == "scale" and use_alpha and alpha is not None:
        transparent = alpha < 255
        occupied, unknown = occupied & ~transparent, unknown | transparent
    return occupied, unknown


def _load_image_map(path: Path, *, occupied_thresh, free_thresh, negate, resolution):
    occ_th, free_th = _thresholds(
        path, DEFAULT_OCCUPIED_THRESH if occupied_thresh is None else occupied_thresh,
        DEFAULT_FREE_THRESH if free_thresh is None else free_thresh)
    neg = False if negate is None else bool(negate)
    occupied, unknown = _image_occupancy(path, "trinary", neg, occ_th, free_th, use_alpha=False)
    res = DEFAULT_IMAGE_RESOLUTION if resolution is None else resolution
    meta = {"format": "image", "mode": "trinary", "negate": neg,
            "occupied_thresh": occ_th, "free_thresh": free_th}
    return occupied, unknown, res, (0.0, 0.0), meta


def _load_ros_yaml(path: Path, *, occupied_thresh, free_thresh, negate, resolution):
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise MapFormatError(f"{path}: cannot read ({e})") from None
    except yaml.YAMLError as e:
        raise MapFormatError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise MapFormatError(f"{path}: expected a YAML mapping with image, resolution and origin")
    for key in ("image", "resolution", "origin"):
        if key not in doc and not (key == "resolution" and resolution is not None):
            raise MapFormatError(f"{path}: missing required key {key!r}")
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapFormatError(f"{path}: 'image' must be a file name, got {image!r}")
    image_path = Path(image) if os.path.isabs(image) else path.parent / image
    res = resolution if resolution is not None else _positive_float(path, "resolution",
                                                                    doc["resolution"])
    origin = doc["origin"]
    if (not isinstance(origin, (list, tuple)) or len(origin) not in (2, 3)
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in origin)):
        raise MapFormatError(f"{path}: 'origin' must be [x, y, yaw] numbers, got {origin!r}")
    yaw = float(origin[2]) if len(origin) == 3 else 0.0
    check_origin_yaw(yaw, str(path))
    mode = doc.get("mode", "trinary")
    if not isinstance(mode, str) or mode.strip().lower() not in MODES:
        raise MapFormatError(f"{path}: 'mode' must be one of {', '.join(MODES)}, got {mode!r}")
    mode = mode.strip().lower()
    neg = _parse_bool(path, "negate", doc.get("negate", 0)) if negate is None else bool(negate)
    occ_th, free_th = _thresholds(
        path, doc.get("occupied_thresh", DEFAULT_OCCUPIED_THRESH) if occupied_thresh is None
        else occupied_thresh,
        doc.get("free_thresh", DEFAULT_FREE_THRESH) if free_thresh is None else free_thresh)
    try:
        occupied, unknown = _image_occupancy(image_path, mode, neg, occ_th, free_th,
                                             use_alpha=True)
    except MapFormatError as e:
        raise MapFormatError(f"{path}: image {image!r}: {e}") from None
    meta = {"format": "ros", "image": str(image_path), "mode": mode, "negate": neg,
            "occupied_thresh": occ_th, "free_thresh": free_th, "yaw": yaw}
    return occupied, unknown, res, (float(origin[0]), float(origin[1])), meta


def _load_npy(path: Path, *, occupied_thresh, free_thresh, negate, resolution):
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise MapFormatError(f"{path}: not a readable .npy array ({e})") from None
    if not isinstance(arr, np.ndarray) or arr.ndim != 2 or arr.size == 0:
        raise MapFormatError(f"{path}: expected a non-empty 2-D array, got shape "
                             f"{getattr(arr, 'shape', None)}")
    if arr.dtype == bool:
        occupied, unknown = arr.copy(), np.zeros(arr.shape, bool)
    elif np.issubdtype(arr.dtype, np.integer):
        lo, hi = int(arr.min()), int(arr.max())
        if lo >= 0 and hi <= 1:
            occupied, unknown = arr == 1, np.zeros(arr.shape, bool)
        elif lo >= -1 and hi <= 100:
            occupied, unknown = ros_occupancy(arr, occupied_thresh, free_thresh, str(path))
        else:
            raise MapFormatError(f"{path}: integer values must be 0/1 or ROS occupancy in "
                                 f"[-1, 100], found {lo}..{hi}")
    elif np.issubdtype(arr.dtype, np.floating):
        finite = arr[np.isfinite(arr)]
        if not finite.size:
            raise MapFormatError(f"{path}: every value is NaN (unknown): there is no map to plan "
                                 f"on (NaN marks unknown cells; give occupancy in [0, 1])")
        if np.isinf(arr).any() or (finite.size and (finite.min() < 0 or finite.max() > 1)):
            raise MapFormatError(f"{path}: float values must be probabilities in [0, 1] or NaN")
        occ_th, free_th = _thresholds(
            path, NPY_PROBABILITY_THRESH if occupied_thresh is None else occupied_thresh,
            NPY_PROBABILITY_THRESH if free_thresh is None else free_thresh)
        occupied, unknown = _classify(arr.astype(np.float64), occ_th, free_th)
    else:
        raise MapFormatError(f"{path}: unsupported array dtype {arr.dtype}")
    res = DEFAULT_IMAGE_RESOLUTION if resolution is None else resolution
    return occupied, unknown, res, (0.0, 0.0), {"format": "npy", "dtype": str(arr.dtype)}


# --------------------------------------------------------------------------------------------
# Region masks
# --------------------------------------------------------------------------------------------

def region_mask(values, shape: tuple[int, int] | None = None, where: str = "region mask") -> np.ndarray:
    """Bool (H, W) region from an array by the module's region rule (bool as is; integers
    nonzero; floats >= 0.5, NaN outside); ConfigError when ``shape`` is given and differs."""
    a = np.asarray(values)
    if shape is not None and a.shape != tuple(shape):
        raise ConfigError(f"{where} has shape {a.shape}, the map is {tuple(shape)}")
    if a.ndim != 2:
        raise ConfigError(f"{where} must be a 2-D array, got shape {a.shape}")
    if a.dtype == bool:
        return a.copy()
    if np.issubdtype(a.dtype, np.integer):
        return a != 0
    if np.issubdtype(a.dtype, np.floating):
        with np.errstate(invalid="ignore"):
            return a >= REGION_CUTOFF
    raise ConfigError(f"{where} has unsupported dtype {a.dtype}")


def load_region_mask(path: str | os.PathLike, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read a region mask file: ``.npy`` (see :func:`region_mask`) or a picture (grey >= 128 is
    region; grey is the mean of RGB, as for maps). MapFormatError for a missing or unreadable
    file, ConfigError when its shape is not ``shape``."""
    p = Path(path)
    if p.is_dir():
        raise MapFormatError(f"{p}: is a folder, not a region mask file")
    if not p.is_file():
        raise MapFormatError(f"region file {p} does not exist")
    if p.suffix.lower() == ".npy":
        try:
            a = np.load(p, allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            raise MapFormatError(f"{p}: not a readable .npy array ({e})") from None
        return region_mask(a, shape, where=f"region {p}")
    grey, _ = _read_image(p)  # MapFormatError when unreadable
    top = float(grey.max())
    if 0 < top < REGION_MIN_GREY:
        raise MapFormatError(f"{p}: region picture has no pixel brighter than {top:g} of 255; "
                             f"region pixels must be white (>= {REGION_MIN_GREY}): save a 0/1 "
                             f"mask as 0/255")
    return region_mask(grey >= REGION_MIN_GREY, shape, where=f"region {p}")


# --------------------------------------------------------------------------------------------
# Saving
# --------------------------------------------------------------------------------------------

def save_map(grid: OccupancyGrid, path: str | os.PathLike) -> Path:
    """Write ``grid`` atomically; the format follows the extension. Returns the path written.

    - ``.yaml``/``.yml``: a ROS map_server YAML plus a trinary ``.pgm`` of the same stem beside
      it (thresholds 0.65 / 0.196, resolution, origin and ``meta["yaw"]`` preserved).
    - ``.png``/``.pgm``: the picture alone (0 occupied, 254 free): resolution and origin are
      lost; loading it back assumes 0.05 m/px and origin (0, 0).
    - ``.npy``: the boolean occupied mask (True = occupied).
    - ``.map``: Moving AI grid (``@`` blocked, ``.`` free).

    In the pictures, an occupied cell that ``meta["unknown"]`` marks unknown is written as 205
    (unknown), so a default load (unknown occupied) gives the same grid and the same unknown mask.
    """
    p = Path(path)
    ext = p.suffix.lower()
    occ = grid.occupied
    if ext in YAML_EXTENSIONS:
        pgm = p.with_suffix(".pgm")
        _atomic_write(pgm, lambda f: _write_picture(grid, f, "PPM"))
        yaw = float(grid.meta.get("yaw", 0.0) or 0.0)
        doc = {"image": pgm.name, "mode": "trinary", "resolution": float(grid.resolution),
               "origin": [float(grid.origin[0]), float(grid.origin[1]), yaw], "negate": 0,
               "occupied_thresh": DEFAULT_OCCUPIED_THRESH, "free_thresh": DEFAULT_FREE_THRESH}
        text = yaml.safe_dump(doc, default_flow_style=None, sort_keys=False)
        _atomic_write(p, lambda f: f.write(text.encode("utf-8")))
    elif ext in (".png", ".pgm"):
        fmt = "PNG" if ext == ".png" else "PPM"
        _atomic_write(p, lambda f: _write_picture(grid, f, fmt))
    elif ext == ".npy":
        _atomic_write(p, lambda f: np.save(f, occ, allow_pickle=False))
    elif ext == ".map":
        rows = np.where(occ, ord("@"), ord(".")).astype(np.uint8)
        body = b"\n".join(r.tobytes() for r in rows)
        head = f"type octile\nheight {grid.height}\nwidth {grid.width}\nmap\n".encode()
        _atomic_write(p, lambda f: f.write(head + body + b"\n"))
    else:
        raise MapFormatError(f"{p}: cannot save as {p.suffix!r} (use .yaml, .png, .pgm, .npy "
                             f"or .map)")
    return p


def map_picture(grid: OccupancyGrid) -> np.ndarray:
    """The grey picture save_map writes (uint8 (H, W): 0 occupied, 205 unknown, 254 free); the
    HTTP viewer shows the same picture."""
    occ = grid.occupied
    img = np.where(occ, OCCUPIED_GREY, FREE_GREY).astype(np.uint8)
    unknown = grid.meta.get("unknown")
    if isinstance(unknown, np.ndarray) and unknown.shape == occ.shape:
        img[occ & unknown.astype(bool)] = UNKNOWN_GREY
    return img


def _write_picture(grid: OccupancyGrid, f: IO[bytes], fmt: str) -> None:
    Image.fromarray(map_picture(grid)).save(f, format=fmt)  # uint8 (H, W) -> mode "L"


def _atomic_write(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """cprpn.fsutil.atomic_open, with a write failure reported as MapFormatError."""
    try:
        with atomic_open(path) as f:
            write(f)
    except OSError as e:
        raise MapFormatError(f"{path}: cannot write ({e})") from None
