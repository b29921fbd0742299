"""The maps a service instance plans on: the shared real maps, preloaded, plus uploads.

Maps are kept as loaded (unknown cells occupied, as every loader does) and inflated per robot
radius on demand, with a small cache, so a viewer re-planning on one map pays the inflation once.
Uploads go through ``cprpn.maps.io.load_map`` like any file; the store only adds the checks a
public endpoint needs (file names, a YAML's image reference, size limits). An upload's id is
its content address (:func:`cprpn.serve.mapdir.map_id`); with a :class:`MapDirectory` uploads
are also written to disk, so a restarted service, or another process on the same directory,
serves them, and a map deleted through any process is gone from every process (a cached upload
is served only while its file exists).

Costmaps (Nav2's cell values, for cost-aware planning) are uploaded for a stored map and kept
the same way: content-addressed (:func:`cprpn.serve.mapdir.costmap_id`), in memory and in the
directory; the grids planning on them needs (blocked cells, per robot radius) are cached like
the inflated maps, and their cell costs and lethal-cell distances are computed once.
"""
from __future__ import annotations

import logging
import tempfile
import threading
import warnings
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from PIL import Image

from cprpn.errors import MapFormatError
from cprpn.maps.grid import OccupancyGrid
from cprpn.maps.io import IMAGE_EXTENSIONS, YAML_EXTENSIONS, load_map
from cprpn.serve.limits import LimitExceeded, Limits
from cprpn.search.costmap import Costmap, read_costmap
from cprpn.serve.mapdir import MapDirectory, costmap_id, map_id

log = logging.getLogger(__name__)

SINGLE_FILE_EXTENSIONS = (*IMAGE_EXTENSIONS, ".map", ".npy")


@dataclass(frozen=True)
class StoredMap:
    id: str
    name: str
    source: str  # "shared" or "upload"
    grid: OccupancyGrid

    def info(self) -> dict:
        g = self.grid
        return {"id": self.id, "name": self.name, "source": self.source, "width": g.width,
                "height": g.height, "resolution_m": g.resolution, "origin_m": list(g.origin),
                "format": g.meta.get("format")}


@dataclass(frozen=True)
class StoredCostmap:
    """A costmap uploaded for map ``map_id`` (its values with the map's geometry), and the two
    whole-map fields a cost-aware plan reads: the cell costs and the lethal-cell distances."""

    id: str
    map_id: str
    name: str
    costmap: Costmap
    cost: np.ndarray
    distance: np.ndarray

    def info(self) -> dict:
        v = self.costmap.values
        return {"id": self.id, "map_id": self.map_id, "name": self.name, "width": int(v.shape[1]),
                "height": int(v.shape[0]), "lethal_px": int((v == 100).sum()),
                "inscribed_px": int((v == 99).sum()), "unknown_px": int((v == -1).sum())}


class UnknownMap(KeyError):
    """No map with this id (answered with 404)."""


class UnknownCostmap(KeyError):
    """No costmap with this id (answered with 404)."""


class ReadOnlyMap(Exception):
    """A shared map cannot be deleted (answered with 403)."""


class MapStore:
    """Thread-safe map registry: ids -> StoredMap, and (id, radius) -> inflated grid; uploads
    also in ``directory`` when given (persistent, shared between processes)."""

    def __init__(self, limits: Limits, directory: MapDirectory | None = None) -> None:
        self.limits = limits
        self.directory = directory
        self._maps: OrderedDict[str, StoredMap] = OrderedDict()
        self._inflated: OrderedDict[tuple[str, float], OccupancyGrid] = OrderedDict()
        self._costmaps: OrderedDict[str, StoredCostmap] = OrderedDict()
        self._costmap_grids: OrderedDict[tuple[str, bool, float], OccupancyGrid] = OrderedDict()
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ reading
    def get(self, map_id: str) -> StoredMap:
        with self._lock:
            m = self._maps.get(map_id)
        d = self.directory
        if m is not None and m.source == "upload" and d is not None and not d.has(map_id):
            self._forget(map_id)  # deleted or evicted through another process
            m = None
        elif m is None and d is not None:
            found = d.get(map_id)
            if found is not None:
                m = StoredMap(map_id, found[1], "upload", found[0])
                self._put(m)
        if m is None:
            raise UnknownMap(map_id)
        return m

    def list(self) -> list[dict]:
        if self.directory is not None:  # uploads through other processes, or before a restart
            with self._lock:
                known = set(self._maps)
            for mid in self.directory.ids()[-self.limits.max_uploaded_maps:]:
                if mid not in known:
                    try:
                        self.get(mid)
                    except UnknownMap:  # corrupt (logged) or deleted meanwhile
                        pass
        with self._lock:
            maps = list(self._maps.values())
        d = self.directory
        return [m.info() for m in maps if m.source != "upload" or d is None or d.has(m.id)]

    def delete(self, map_id: str) -> None:
        """Forget an upload here and on disk; UnknownMap when there is none, ReadOnlyMap for a
        shared map."""
        with self._lock:
            m = self._maps.get(map_id)
        if m is not None and m.source == "shared":
            raise ReadOnlyMap(f"map {map_id!r} is one of the shared maps: it cannot be deleted")
        on_disk = self.directory.delete(map_id) if self.directory is not None else False
        if m is None and not on_disk:
            raise UnknownMap(map_id)
        self._forget(map_id)

    def inflated(self, map_id: str, radius_m: float) -> OccupancyGrid:
        """The map grown by ``radius_m`` (cached; CPU work, call it off the event loop)."""
        key = (map_id, round(float(radius_m), 9))
        with self._lock:
            g = self._inflated.get(key)
            if g is not None:
                self._inflated.move_to_end(key)
                return g
        g = self.get(map_id).grid.inflate(radius_m)
        with self._lock:
            self._inflated[key] = g
            while len(self._inflated) > self.limits.inflated_cache:
                self._inflated.popitem(last=False)
        return g

    # ------------------------------------------------------------------ costmaps
    def add_costmap(self, map_id: str, files: list[tuple[str, bytes]]) -> StoredCostmap:
        """Store a costmap for map ``map_id``: one ``.npy`` of Nav2 values -1..100 (row 0 the
        top, the map's size), or ``map_saver_cli --mode raw``'s ``.yaml`` plus its image.
        UnknownMap, MapFormatError (a bad file, another size) or LimitExceeded."""
        grid = self.get(map_id).grid
        if not files:
            raise MapFormatError("no file uploaded (send the costmap as 'files')")
        named = [(_safe_name(name), data) for name, data in files]
        with tempfile.TemporaryDirectory(prefix="cprpn-costmap-") as tmp:
            pair = self._yaml_pair(named, tmp, "costmap", "a raw costmap")
            if pair is not None:
                main, display = pair
            else:
                if len(named) != 1 or Path(named[0][0]).suffix.lower() != ".npy":
                    raise MapFormatError("upload one costmap .npy, or a map_saver_cli --mode raw "
                                         f".yaml plus its image; got {len(named)} file(s)")
                display, data = named[0]
                main = Path(tmp) / "costmap.npy"
                main.write_bytes(data)
            with _named_as(display, main, tmp):
                cm = read_costmap(main, grid)
        cid = self.directory.put_costmap(map_id, cm.values, display) if self.directory is not None \
            else costmap_id(map_id, cm.values)
        return self._put_costmap(cid, map_id, display, cm)

    def get_costmap(self, cid: str) -> StoredCostmap:
        """The costmap with id ``cid`` (from this process or the directory); UnknownCostmap."""
        with self._lock:
            c = self._costmaps.get(cid)
        if c is not None:
            return c
        found = self.directory.get_costmap(cid) if self.directory is not None else None
        if found is None:
            raise UnknownCostmap(cid)
        mid, values, name = found
        grid = self.get(mid).grid  # UnknownMap when its map is gone
        return self._put_costmap(cid, mid, name, Costmap(values, grid.resolution, grid.origin))

    def costmap_grid(self, cid: str, inscribed: bool, radius_m: float) -> OccupancyGrid:
        """The grid a plan on costmap ``cid`` runs on (cached): its blocked cells (with the
        inscribed ones for a point robot, without for a robot whose footprint is checked) and
        its map's obstacles, inflated by ``radius_m``."""
        key = (cid, bool(inscribed), round(float(radius_m), 9))
        with self._lock:
            g = self._costmap_grids.get(key)
            if g is not None:
                self._costmap_grids.move_to_end(key)
                return g
        c = self.get_costmap(cid)
        base = self.get(c.map_id).grid
        g = c.costmap.on_map(base, inscribed, costmap=cid).inflate(radius_m)
        with self._lock:
            self._costmap_grids[key] = g
            while len(self._costmap_grids) > self.limits.inflated_cache:
                self._costmap_grids.popitem(last=False)
        return g

    def _put_costmap(self, cid: str, mid: str, name: str, cm: Costmap) -> StoredCostmap:
        stored = StoredCostmap(cid, mid, name, cm, cm.cell_cost(), cm.lethal_distance())
        with self._lock:
            self._costmaps[cid] = stored
            self._costmaps.move_to_end(cid)
            while len(self._costmaps) > self.limits.max_uploaded_maps:
                old, _ = self._costmaps.popitem(last=False)
                for key in [k for k in self._costmap_grids if k[0] == old]:
                    del self._costmap_grids[key]
        return stored

    # ------------------------------------------------------------------ adding
    def add_shared(self, maps_dir: Path | None) -> list[str]:
        """Load every map file one folder below ``maps_dir`` (ros/, movingai/, ...); a file that
        fails to load or is over the pixel limit is logged and skipped. Returns the ids added."""
        if maps_dir is None or not Path(maps_dir).is_dir():
            return []
        added = []
        for path in _shared_map_files(Path(maps_dir)):
            map_id = shared_map_id(path)
            try:
                grid = load_map(path)
                self._check_pixels(grid.width * grid.height, path.name)
            except (MapFormatError, LimitExceeded) as e:
                log.warning("shared map %s skipped: %s", path, e)
                continue
            self._put(StoredMap(map_id, f"{path.parent.name}/{path.name}", "shared", grid))
            added.append(map_id)
        return added

    def _yaml_pair(self, named: list[tuple[str, bytes]], tmp: str, stem: str,
                   what: str) -> tuple[Path, str] | None:
        """An upload of a YAML and its image written to ``tmp`` (the YAML as ``stem``.yaml, the
        image under the name the YAML gives it, its pixels checked): (the YAML's path, its
        name), or None when no YAML was sent; MapFormatError naming ``what`` otherwise."""
        yamls = [f for f in named if Path(f[0]).suffix.lower() in YAML_EXTENSIONS]
        if not yamls:
            return None
        if len(yamls) != 1 or len(named) != 2:
            raise MapFormatError(f"{what} is one .yaml plus the one image it names; "
                                 f"got {len(named)} file(s) with {len(yamls)} YAML")
        (yname, ydata), = yamls
        iname, idata = next(f for f in named if f is not yamls[0])
        main = Path(tmp) / f"{stem}.yaml"
        main.write_bytes(ydata)
        image = Path(tmp) / _yaml_image_name(ydata, yname)
        image.write_bytes(idata)
        self._check_image_pixels(image, iname)
        return main, yname

    def add_upload(self, files: list[tuple[str, bytes]]) -> StoredMap:
        """Store an uploaded map: one file (image, Moving AI ``.map``, ``.npy``) or a ROS YAML
        plus its image. Raises MapFormatError (bad files) or LimitExceeded (too many pixels)."""
        if not files:
            raise MapFormatError("no file uploaded (send the map as 'files')")
        named = [(_safe_name(name), data) for name, data in files]
        with tempfile.TemporaryDirectory(prefix="cprpn-upload-") as tmp:
            pair = self._yaml_pair(named, tmp, "map", "a ROS map")
            if pair is not None:
                main, display = pair
            else:
                if len(named) != 1:
                    raise MapFormatError(f"upload one map file, or a ROS .yaml plus its image; "
                                         f"got {len(named)} files")
                display, data = named[0]
                ext = Path(display).suffix.lower()
                if ext not in SINGLE_FILE_EXTENSIONS:
                    raise MapFormatError(f"{display}: unsupported map file (use .yaml + image, "
                                         f"{', '.join(SINGLE_FILE_EXTENSIONS)})")
                main = Path(tmp) / f"map{ext}"
                main.write_bytes(data)
                if ext in IMAGE_EXTENSIONS:
                    self._check_image_pixels(main, display)
            with _named_as(display, main, tmp):
                grid = load_map(main)
        self._check_pixels(grid.width * grid.height, display)
        meta = {k: v for k, v in grid.meta.items() if k not in ("source", "image")}
        grid = OccupancyGrid(grid.occupied, grid.resolution, grid.origin,
                             {**meta, "source": display})
        mid = self.directory.put(grid, display) if self.directory is not None else map_id(grid)
        stored = StoredMap(mid, display, "upload", grid)
        self._put(stored)
        return stored

    # ------------------------------------------------------------------ internals
    def _put(self, m: StoredMap) -> None:
        """Keep ``m`` in memory (the most recent max_uploaded_maps uploads; older ones stay on
        disk when there is a directory)."""
        with self._lock:
            self._maps[m.id] = m
            self._maps.move_to_end(m.id)
            uploads = [k for k, v in self._maps.items() if v.source == "upload"]
            for old in uploads[:max(0, len(uploads) - self.limits.max_uploaded_maps)]:
                self._drop(old)

    def _forget(self, map_id: str) -> None:
        with self._lock:
            self._drop(map_id)

    def _drop(self, map_id: str) -> None:  # the caller holds the lock
        self._maps.pop(map_id, None)
        for key in [k for k in self._inflated if k[0] == map_id]:
            del self._inflated[key]

    def _check_pixels(self, n: int, name: str) -> None:
        if n > self.limits.max_map_pixels:
            raise LimitExceeded(f"{name}: {n} pixels, the limit is {self.limits.max_map_pixels}")

    def _check_image_pixels(self, path: Path, name: str) -> None:
        """Refuse a huge picture from its header, before it is decoded."""
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # PIL's decompression-bomb warning: we check
                with Image.open(path) as im:
                    w, h = im.size
        except Exception:  # noqa: BLE001 (unreadable: load_map says why)
            return
        self._check_pixels(w * h, name)


def _safe_name(name: str | None) -> str:
    """The base name of an uploaded file; refuses empty names."""
    base = Path((name or "").replace("\\", "/")).name
    if not base or base in (".", ".."):
        raise MapFormatError("every uploaded file needs a file name")
    return base


def _yaml_image_name(data: bytes, name: str) -> str:
    """The ``image`` a ROS YAML names, which must be a bare file name: an upload may not point
    the loader at files on the server."""
    try:
        doc = yaml.safe_load(data.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError) as e:
        raise MapFormatError(f"{name}: not valid YAML ({str(e).splitlines()[0]})") from None
    image = doc.get("image") if isinstance(doc, dict) else None
    if not isinstance(image, str) or not image.strip():
        raise MapFormatError(f"{name}: missing required key 'image'")
    if Path(image).name != image or image in (".", ".."):
        raise MapFormatError(f"{name}: 'image' must be a file name without folders, got {image!r}")
    if image.lower() in ("map.yaml",):
        raise MapFormatError(f"{name}: 'image' names the YAML itself")
    return image


@contextmanager
def _named_as(display: str, main: Path, tmp: str) -> Iterator[None]:
    """A MapFormatError raised inside names the user's file, not its temporary copy."""
    try:
        yield
    except MapFormatError as e:
        raise MapFormatError(str(e).replace(str(main), display).replace(tmp + "/", "")) from None


def shared_map_id(path: Path) -> str:
    """The id a shared map file is served under: its folder and stem (``ros-tb3_sandbox``)."""
    return f"{path.parent.name}-{path.stem}"


def shared_map_path(maps_dir: Path, map_id: str) -> Path:
    """The file shared map ``map_id`` is loaded from (benchmarks load the map the service plans
    on); KeyError when ``maps_dir`` has none."""
    for path in _shared_map_files(Path(maps_dir)):
        if shared_map_id(path) == map_id:
            return path
    raise KeyError(f"no shared map {map_id!r} in {maps_dir}")


def _shared_map_files(root: Path) -> list[Path]:
    """Map files one folder below ``root``: YAMLs, Moving AI maps, and images no YAML uses."""
    out = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        files = sorted(p for p in folder.iterdir() if p.is_file())
        yaml_stems = {p.stem for p in files if p.suffix.lower() in YAML_EXTENSIONS}
        for p in files:
            ext = p.suffix.lower()
            if ext in YAML_EXTENSIONS or ext == ".map" or (
                    ext in IMAGE_EXTENSIONS and p.stem not in yaml_stems):
                out.append(p)
    return out
