"""The maps bench problems are posed on: rebuilt from a problem's source, inflated, cached.

A problem stores how to make its map (a forest seed, a family seed, a file path), not the map;
this module turns that source into the read-only inflated free mask, keeping a few masks in a
cache bounded by count and bytes (a 7680 px mask is 59 MB), and tells the map's resolution.
"""
from __future__ import annotations

import functools
import json
from collections import OrderedDict

import numpy as np

from cprpn.errors import ConfigError


def _forest_grid(seed: int, density: str, size_px: int, keep_scale: bool = False):
    from cprpn.maps.forest import random_forest

    return random_forest(int(seed), density, size_px=int(size_px), keep_scale=keep_scale)


FREE_CACHE_ENTRIES = 8
FREE_CACHE_BYTES = 64 << 20  # a 7680 px mask is 59 MB: large maps are kept one at a time


class _FreeCache:
    """Inflated free masks by source, least recently used out, bounded by count and bytes.

    The newest mask is always kept, so a worker looping over one map's problems builds it once;
    the byte bound keeps the bench's own memory small beside the planners it measures.
    """

    def __init__(self) -> None:
        self._items: OrderedDict[tuple[str, float], np.ndarray] = OrderedDict()

    def get(self, key: tuple[str, float]) -> np.ndarray:
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        free = _build_free(*key)
        self._items[key] = free
        while len(self._items) > 1 and (len(self._items) > FREE_CACHE_ENTRIES or
                                        sum(v.nbytes for v in self._items.values()) > FREE_CACHE_BYTES):
            self._items.popitem(last=False)
        return free

    def clear(self) -> None:
        self._items.clear()


_FREE = _FreeCache()


def _build_free(source_json: str, inflation_px: float) -> np.ndarray:
    from cprpn.maps.grid import inflate_mask
    from cprpn.maps.io import load_map

    src = json.loads(source_json)
    if src["kind"] == "forest":
        grid = _forest_grid(src["seed"], src["density"], src["size_px"], src.get("keep_scale", False))
    elif src["kind"] == "family":
        from cprpn.data.build import env_map

        grid = env_map(src["seed"], src["family"], None, src["size_px"])
    elif src["kind"] == "file":
        grid = load_map(src["path"])
    else:
        raise ConfigError(f"unknown map source kind {src['kind']!r}")
    free = inflate_mask(grid.occupied, float(inflation_px))
    del grid
    np.logical_not(free, out=free)
    free.setflags(write=False)
    return free


def _free_cached(source_json: str, inflation_px: float) -> np.ndarray:
    return _FREE.get((source_json, float(inflation_px)))


def problem_resolution(problem) -> float | None:
    """Metres per pixel of the problem's map: the forests' and families' 0.05 m, or what the map
    file says."""
    if problem.source.get("kind") in ("forest", "family"):
        from cprpn.maps.forest import RESOLUTION_M

        return RESOLUTION_M
    path = problem.source.get("path")
    return _resolution_cached(str(path)) if path else None


@functools.lru_cache(maxsize=64)
def _resolution_cached(path: str) -> float:
    from cprpn.maps.io import load_map

    return float(load_map(path).resolution)


def problem_free(problem) -> np.ndarray:
    """The inflated free mask (read-only, cached) the problem is posed on."""
    return _free_cached(json.dumps(problem.source, sort_keys=True), float(problem.inflation_px))
