"""A directory of uploaded maps that survives restarts and is shared by every process on it.

Why content-addressed: the same map uploaded twice, by two robots, or after a restart gets the
same id (``u-`` + the sha256 of the occupancy's shape and bits, the resolution rounded to 1e-9
and the origin), so a fleet can cache ids, and a file can be verified on load by hashing it
again: a file whose content does not match its name is reported and skipped, never served.

Layout: ``ROOT/<id>.npz`` (occupancy packed 8 pixels per byte, resolution, origin, display
name, the loader's metadata as JSON), written atomically (temporary file + rename), so a crash
or a second writer never leaves a half file under a map's name. Costmaps uploaded for a map
(``POST /v1/costmaps``) live beside them as ``ROOT/c-<sha256>.npz`` (the map's id and the Nav2
cell values), addressed and verified the same way. Least-recently-used eviction by file
modification time (touched on every read), maps and costmaps together, to a size cap in bytes.
"""
from __future__ import annotations

import errno
import hashlib
import json
import logging
import os
from pathlib import Path

import numpy as np

from cprpn.fsutil import atomic_path
from cprpn.maps.grid import OccupancyGrid

log = logging.getLogger(__name__)

UPLOAD_ID_PREFIX = "u-"
COSTMAP_ID_PREFIX = "c-"
SUFFIX = ".npz"
DEFAULT_STORE_BYTES = 2 * 1024 ** 3  # 2 GiB of packed maps (a 4000 x 4000 map: 2 MB)


def map_id(grid: OccupancyGrid) -> str:
    """The content address of ``grid``: ``u-`` + sha256 of its shape, packed occupancy,
    resolution (rounded to 1e-9 m) and origin."""
    occ = np.ascontiguousarray(grid.occupied, dtype=bool)
    h = hashlib.sha256()
    h.update(np.asarray(occ.shape, np.int64).tobytes())
    h.update(np.packbits(occ, axis=None).tobytes())
    h.update(repr(round(float(grid.resolution), 9)).encode())
    h.update(np.asarray([float(v) for v in grid.origin], np.float64).tobytes())
    return UPLOAD_ID_PREFIX + h.hexdigest()


def costmap_id(map_id: str, values: np.ndarray) -> str:
    """The content address of a costmap for map ``map_id``: ``c-`` + sha256 of the map's id, the
    values' shape and the values (int8)."""
    v = np.ascontiguousarray(values, dtype=np.int8)
    h = hashlib.sha256(map_id.encode() + b"\0")
    h.update(np.asarray(v.shape, np.int64).tobytes())
    h.update(v.tobytes())
    return COSTMAP_ID_PREFIX + h.hexdigest()


def default_store_dir() -> Path:
    """$CPRPN_STORE, else $XDG_DATA_HOME/cprpn/maps, else ~/.local/share/cprpn/maps."""
    env = os.environ.get("CPRPN_STORE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "cprpn" / "maps"


def writable_folder(root: str | os.PathLike) -> Path:
    """``root`` as a folder this process can write in, created (with its parents) when missing;
    OSError whose ``strerror`` says why not in a few words (a file is there, a parent is a file,
    no permission, a read-only file system)."""
    path = Path(root)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "it is a file", str(path))
    path.mkdir(parents=True, exist_ok=True)
    if not os.access(path, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, "not writable", str(path))
    return path


class MapDirectory:
    """The uploads of every process that opens ``root``: put, get (verified), delete, LRU."""

    def __init__(self, root: str | os.PathLike, max_bytes: int = DEFAULT_STORE_BYTES) -> None:
        self.root = writable_folder(root)
        self.max_bytes = int(max_bytes)

    def path(self, mid: str) -> Path:
        return self.root / f"{mid}{SUFFIX}"

    def ids(self) -> list[str]:
        """Ids of the files present, least recently used first (not verified: :meth:`get` does)."""
        files = [p for p in self.root.glob(f"{UPLOAD_ID_PREFIX}*{SUFFIX}") if _is_id(p.stem)]
        return [p.stem for p in sorted(files, key=_mtime)]

    def has(self, mid: str) -> bool:
        return _is_id(mid) and self.path(mid).is_file()

    def put(self, grid: OccupancyGrid, name: str) -> str:
        """Store ``grid`` under its content address (kept as it is when already there: only
        touched); evicts the least recently used others beyond the size cap. Returns the id."""
        mid = map_id(grid)
        path = self.path(mid)
        if path.is_file() and self._read(mid) is not None:
            os.utime(path)
            return mid
        occ = np.ascontiguousarray(grid.occupied, dtype=bool)
        meta = {k: v for k, v in grid.meta.items() if _jsonable(v)}
        extra = {}
        unknown = grid.meta.get("unknown")
        if isinstance(unknown, np.ndarray) and unknown.shape == occ.shape:  # drawn grey by the viewer
            extra["unknown"] = np.packbits(unknown.astype(bool), axis=None)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, bits=np.packbits(occ, axis=None), shape=np.asarray(occ.shape, np.int64),
                         resolution=np.float64(grid.resolution), origin=np.asarray(grid.origin, np.float64),
                         name=np.str_(name), meta=np.str_(json.dumps(meta)), **extra)
        self._evict(keep=mid)
        return mid

    def get(self, mid: str) -> tuple[OccupancyGrid, str] | None:
        """(grid, display name), or None when there is no such file or it is corrupt (logged)."""
        if not self.has(mid):
            return None
        out = self._read(mid)
        if out is not None:
            try:
                os.utime(self.path(mid))
            except OSError:  # deleted by another process meanwhile: still a good read
                pass
        return out

    def put_costmap(self, map_id: str, values: np.ndarray, name: str) -> str:
        """Store costmap ``values`` for map ``map_id`` under its content address (touched when
        already there); returns the id."""
        cid = costmap_id(map_id, values)
        path = self.path(cid)
        if path.is_file() and self.get_costmap(cid) is not None:
            return cid
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, values=np.ascontiguousarray(values, dtype=np.int8), map_id=np.str_(map_id),
                         name=np.str_(name))
        self._evict(keep=cid)
        return cid

    def get_costmap(self, cid: str) -> tuple[str, np.ndarray, str] | None:
        """(map id, values, display name), or None when there is no such file or it is corrupt
        (logged)."""
        if not _is_id(cid, COSTMAP_ID_PREFIX):
            return None
        path = self.path(cid)
        try:
            with np.load(path, allow_pickle=False) as z:
                out = str(z["map_id"]), np.asarray(z["values"], dtype=np.int8), str(z["name"])
            os.utime(path)
        except FileNotFoundError:
            return None
        except Exception as e:  # noqa: BLE001 (any unreadable file is corrupt: report, skip)
            log.warning("map store: %s is corrupt and skipped (%s: %s)", path, type(e).__name__, e)
            return None
        if costmap_id(out[0], out[1]) != cid:
            log.warning("map store: %s does not hash to its name: corrupt, skipped", path)
            return None
        return out

    def delete(self, mid: str) -> bool:
        """Remove the map's file; False when there was none."""
        if not _is_id(mid):
            return False
        try:
            self.path(mid).unlink()
            return True
        except FileNotFoundError:
            return False

    def _read(self, mid: str) -> tuple[OccupancyGrid, str] | None:
        path = self.path(mid)
        try:
            with np.load(path, allow_pickle=False) as z:
                shape = tuple(int(v) for v in z["shape"])
                n = shape[0] * shape[1]
                occ = np.unpackbits(z["bits"], count=n).astype(bool).reshape(shape)
                meta = json.loads(str(z["meta"]))
                if "unknown" in z.files:
                    meta["unknown"] = np.unpackbits(z["unknown"], count=n).astype(bool).reshape(shape)
                grid = OccupancyGrid(occ, float(z["resolution"]), tuple(float(v) for v in z["origin"]), meta)
                name = str(z["name"])
        except FileNotFoundError:
            return None
        except Exception as e:  # noqa: BLE001 (any unreadable file is corrupt: report, skip)
            log.warning("map store: %s is corrupt and skipped (%s: %s)", path, type(e).__name__, e)
            return None
        if map_id(grid) != mid:
            log.warning("map store: %s does not hash to its name: corrupt, skipped", path)
            return None
        return grid, name

    def _evict(self, keep: str) -> None:
        costmaps = [p for p in self.root.glob(f"{COSTMAP_ID_PREFIX}*{SUFFIX}") if _is_id(p.stem, COSTMAP_ID_PREFIX)]
        files = sorted([self.path(i) for i in self.ids()] + costmaps, key=_mtime)
        total = sum(_size(p) for p in files)
        for p in files:
            if total <= self.max_bytes:
                break
            if p.stem == keep:
                continue
            total -= _size(p)
            p.unlink(missing_ok=True)
            log.info("map store: evicted %s (least recently used, over %d bytes)", p.stem, self.max_bytes)


def _is_id(text: str, prefix: str = UPLOAD_ID_PREFIX) -> bool:
    digest = text[len(prefix):]
    return text.startswith(prefix) and len(digest) == 64 and all(c in "0123456789abcdef" for c in digest)


def _jsonable(v) -> bool:
    try:
        json.dumps(v)
        return True
    except (TypeError, ValueError):
        return False


def _mtime(p: Path) -> float:
    try:
        return p.stat().st_mtime
    except FileNotFoundError:
        return 0.0


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except FileNotFoundError:
        return 0
