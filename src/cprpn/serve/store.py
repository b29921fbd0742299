"""The maps a service instance plans on: the shared real maps, preloaded, plus uploads.

Maps are kept as loaded (unknown cells occupied, as every loader does) and inflated per robot
radius on demand, with a small cache, so a viewer re-planning on one map pays the inflation once.
Uploads go through ``cprpn.maps.io.load_map`` like any file; the store only adds the checks a
public endpoint needs (file names, a YAML's image reference, size limits).
"""
from __future__ import annotations

import logging
import secrets
import tempfile
import threading
import warnings
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import yaml
from PIL import Image

from cprpn.errors import MapFormatError
from cprpn.maps.grid import OccupancyGrid
from cprpn.maps.io import IMAGE_EXTENSIONS, YAML_EXTENSIONS, load_map
from cprpn.serve.limits import LimitExceeded, Limits

log = logging.getLogger(__name__)

SINGLE_FILE_EXTENSIONS = (*IMAGE_EXTENSIONS, ".map", ".npy")
UPLOAD_ID_PREFIX = "u-"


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


class UnknownMap(KeyError):
    """No map with this id (answered with 404)."""


class MapStore:
    """Thread-safe map registry: ids -> StoredMap, and (id, radius) -> inflated grid."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self._maps: OrderedDict[str, StoredMap] = OrderedDict()
        self._inflated: OrderedDict[tuple[str, float], OccupancyGrid] = OrderedDict()
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ reading
    def get(self, map_id: str) -> StoredMap:
        with self._lock:
            m = self._maps.get(map_id)
        if m is None:
            raise UnknownMap(map_id)
        return m

    def list(self) -> list[dict]:
        with self._lock:
            return [m.info() for m in self._maps.values()]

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

    # ------------------------------------------------------------------ adding
    def add_shared(self, maps_dir: Path | None) -> list[str]:
        """Load every map file one folder below ``maps_dir`` (ros/, movingai/, ...); a file that
        fails to load or is over the pixel limit is logged and skipped. Returns the ids added."""
        if maps_dir is None or not Path(maps_dir).is_dir():
            return []
        added = []
        for path in _shared_map_files(Path(maps_dir)):
            map_id = f"{path.parent.name}-{path.stem}"
            try:
                grid = load_map(path)
                self._check_pixels(grid.width * grid.height, path.name)
            except (MapFormatError, LimitExceeded) as e:
                log.warning("shared map %s skipped: %s", path, e)
                continue
            self._put(StoredMap(map_id, f"{path.parent.name}/{path.name}", "shared", grid))
            added.append(map_id)
        return added

    def add_upload(self, files: list[tuple[str, bytes]]) -> StoredMap:
        """Store an uploaded map: one file (image, Moving AI ``.map``, ``.npy``) or a ROS YAML
        plus its image. Raises MapFormatError (bad files) or LimitExceeded (too many pixels)."""
        if not files:
            raise MapFormatError("no file uploaded (send the map as 'files')")
        named = [(_safe_name(name), data) for name, data in files]
        yamls = [f for f in named if Path(f[0]).suffix.lower() in YAML_EXTENSIONS]
        with tempfile.TemporaryDirectory(prefix="cprpn-upload-") as tmp:
            if yamls:
                if len(yamls) != 1 or len(named) != 2:
                    raise MapFormatError("a ROS map is one .yaml plus the one image it names; "
                                         f"got {len(named)} file(s) with {len(yamls)} YAML")
                (yname, ydata), = yamls
                iname, idata = next(f for f in named if f is not yamls[0])
                image_ref = _yaml_image_name(ydata, yname)
                main = Path(tmp) / "map.yaml"
                main.write_bytes(ydata)
                image = Path(tmp) / image_ref  # saved under the name the YAML gives it
                image.write_bytes(idata)
                self._check_image_pixels(image, iname)
                display = yname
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
            try:
                grid = load_map(main)
            except MapFormatError as e:  # name the user's file, not the temporary one
                raise MapFormatError(str(e).replace(str(main), display).replace(tmp + "/", "")) \
                    from None
        self._check_pixels(grid.width * grid.height, display)
        meta = {k: v for k, v in grid.meta.items() if k not in ("source", "image")}
        grid = OccupancyGrid(grid.occupied, grid.resolution, grid.origin,
                             {**meta, "source": display})
        stored = StoredMap(UPLOAD_ID_PREFIX + secrets.token_hex(6), display, "upload", grid)
        self._put(stored)
        return stored

    # ------------------------------------------------------------------ internals
    def _put(self, m: StoredMap) -> None:
        with self._lock:
            self._maps[m.id] = m
            uploads = [k for k, v in self._maps.items() if v.source == "upload"]
            for old in uploads[:max(0, len(uploads) - self.limits.max_uploaded_maps)]:
                del self._maps[old]
                for key in [k for k in self._inflated if k[0] == old]:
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
