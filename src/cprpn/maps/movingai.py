"""Moving AI grid maps (``.map``) and benchmark scenarios (``.scen``).

The format of https://movingai.com/benchmarks (Sturtevant 2012): a header (``type octile``,
optional in some published maps; ``height``; ``width``; ``map``) then one character per cell,
``.``/``G``/``S`` passable, everything else blocked. Scenario rows give the optimal 8-connected
length without corner cutting, the convention of :func:`cprpn.search.astar.astar`.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cprpn.errors import MapFormatError

DEFAULT_MOVINGAI_RESOLUTION = 1.0  # m/px: the format has no scale; one cell per metre


def _read_lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise MapFormatError(f"{path}: cannot read as ASCII text ({e})") from None


MOVINGAI_FREE = frozenset(".GS")


def _load_movingai(path: Path, *, occupied_thresh, free_thresh, negate, resolution):
    lines = _read_lines(path)
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) != 2 or parts[0].lower() not in ("type", "height", "width"):
            raise MapFormatError(f"{path}: line {i + 1}: bad header line {lines[i]!r} "
                                 f"(expected 'type' (optional), 'height', 'width', then 'map')")
        header[parts[0].lower()] = parts[1]
        i += 1
    # "type octile" is the only type the format has, and some published maps (lak503d.map of
    # Dragon Age) leave that line out: it is optional; height and width are not.
    missing = [k for k in ("height", "width") if k not in header]
    if i == len(lines) or missing:
        raise MapFormatError(f"{path}: header lacks {', '.join(missing) or 'the map line'}")
    try:
        h, w = int(header["height"]), int(header["width"])
    except ValueError:
        raise MapFormatError(f"{path}: height and width must be integers, got "
                             f"{header['height']!r}, {header['width']!r}") from None
    if h < 1 or w < 1:
        raise MapFormatError(f"{path}: height and width must be positive, got {h}x{w}")
    rows = lines[i + 1:]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != h:
        raise MapFormatError(f"{path}: header says height {h} but {len(rows)} map rows follow")
    for r, row in enumerate(rows):
        if len(row) != w:
            raise MapFormatError(f"{path}: map row {r} has {len(row)} characters, "
                                 f"header says width {w}")
    chars = np.frombuffer("".join(rows).encode("ascii"), dtype=np.uint8).reshape(h, w)
    occupied = ~np.isin(chars, np.frombuffer("".join(sorted(MOVINGAI_FREE)).encode(), np.uint8))
    res = DEFAULT_MOVINGAI_RESOLUTION if resolution is None else resolution
    return occupied, np.zeros((h, w), bool), res, (0.0, 0.0), {
        "format": "movingai", "type": header.get("type", "octile")}


@dataclass(frozen=True)
class ScenarioRow:
    """One Moving AI benchmark query; points are (x, y) = (column, row) pixel centres."""

    bucket: int
    map_name: str
    width: int
    height: int
    start: tuple[float, float]
    goal: tuple[float, float]
    optimal_length: float

    @property
    def reachable(self) -> bool:
        """False for the rows the format marks unreachable (length 0 with start != goal)."""
        return not (self.optimal_length == 0 and self.start != self.goal)


def load_scen(path: str | os.PathLike) -> list[ScenarioRow]:
    """Read a version-1 Moving AI ``.scen`` file: ``bucket map W H sx sy gx gy length`` rows."""
    p = Path(path)
    if not p.is_file():
        raise MapFormatError(f"{p}: no such scenario file")
    lines = _read_lines(p)
    if not lines or lines[0].split()[:1] != ["version"] or len(lines[0].split()) != 2:
        raise MapFormatError(f"{p}: first line must be 'version 1'")
    try:
        version = float(lines[0].split()[1])
    except ValueError:
        version = -1.0
    if version != 1.0:
        raise MapFormatError(f"{p}: unsupported scenario version {lines[0].split()[1]!r} "
                             f"(only version 1)")
    out = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        # Fields are tab-separated; a space-separated file is accepted too (a map name with
        # spaces then spans the middle fields).
        parts = [f.strip() for f in line.split("\t")] if "\t" in line else line.split()
        if len(parts) < 9 or ("\t" in line and len(parts) != 9):
            raise MapFormatError(f"{p}: line {n}: expected 9 fields, got {len(parts)}")
        name = " ".join(parts[1:-7])
        try:
            bucket, w, h, sx, sy, gx, gy = (int(v) for v in [parts[0], *parts[-7:-1]])
            length = float(parts[-1])
        except ValueError:
            raise MapFormatError(f"{p}: line {n}: non-numeric field in {line!r}") from None
        if w < 1 or h < 1 or not (0 <= sx < w and 0 <= gx < w and 0 <= sy < h and 0 <= gy < h):
            raise MapFormatError(f"{p}: line {n}: start/goal outside the {w}x{h} map")
        if not math.isfinite(length) or length < 0:
            raise MapFormatError(f"{p}: line {n}: bad optimal length {parts[-1]!r}")
        out.append(ScenarioRow(bucket, name, w, h, (float(sx), float(sy)),
                               (float(gx), float(gy)), length))
    return out


