"""The on-disk dataset format: shard files and the manifest (no torch here, so builders start fast).

A dataset is a folder of shards plus ``manifest.json``:

``shard-KKKKK.npz`` (K = global shard index) holds environments ``K * envs_per_shard`` up to
``(K + 1) * envs_per_shard - 1`` of the build, written by ``numpy.savez_compressed``. NumPy's
zip container needs no extra dependency, stores a CRC-32 per member (so truncation and bit rot
are caught on read), compresses the bit-packed masks well, and opens anywhere NumPy does.
Members (E environments, N samples, P path points in total; maps packed along the row with
``np.packbits(..., axis=-1)``, so the last axis is ``ceil(W / 8)``):

| member           | dtype / shape          | meaning                                                  |
|------------------|------------------------|----------------------------------------------------------|
| meta             | str (0-d)              | JSON: format name + version, generator versions, every   |
|                  |                        | build parameter, shard index, env seeds, created time,   |
|                  |                        | per-shard statistics                                     |
| env_seed         | int64 (E,)             | environment seeds                                        |
| occupied         | uint8 (E, H, W/8)      | forest map as generated (not inflated), packed           |
| occupied_inflated| uint8 (E, H, W/8)      | map inflated by the robot radius, packed (planning map)  |
| sample_env       | int32 (N,)             | index of each sample's environment in this shard         |
| start, goal      | float32 (N, 2)         | (x, y) pixel points (pixel centres)                      |
| length_anyangle  | float64 (N,)           | length of the any-angle ground-truth path, px            |
| length_8conn     | float64 (N,)           | 8-connected optimal length (no corner cutting), px       |
| path_xy          | float32 (P, 2)         | all any-angle paths, concatenated                        |
| path_offsets     | int64 (N + 1,)         | sample i's path is ``path_xy[off[i]:off[i + 1]]``        |
| mask             | uint8 (N, H, W/8)      | ground-truth corridor masks, packed                      |

A shard is written to ``shard-KKKKK.npz.tmp`` and renamed into place (``os.replace``), so a
shard file is always complete. ``manifest.json`` (also replaced atomically, under a file lock so
several ``--shard i/n`` processes may share one folder) records the format, the build
parameters, and for every complete shard its sha256, sample count and environment range. Readers
trust only shards the manifest lists and check their sha256 before use.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import zipfile
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cprpn.errors import DatasetError

FORMAT_NAME = "cprpn-corridor-dataset"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SHARD_MEMBERS = ("meta", "env_seed", "occupied", "occupied_inflated", "sample_env", "start", "goal",
                 "length_anyangle", "length_8conn", "path_xy", "path_offsets", "mask")


def shard_name(index: int) -> str:
    """File name of global shard ``index``."""
    return f"shard-{int(index):05d}.npz"


@dataclass
class Sample:
    """One ground-truth sample as plain NumPy data (no augmentation unless asked for)."""

    free: np.ndarray          # (H, W) bool, inflated map, True = free
    start: np.ndarray         # (2,) float64 (x, y)
    goal: np.ndarray          # (2,) float64 (x, y)
    path: np.ndarray          # (K, 2) float64 any-angle path from start to goal
    mask: np.ndarray          # (H, W) bool corridor (subset of free)
    length_anyangle: float    # px
    length_8conn: float       # px
    env_seed: int


@dataclass
class EnvRecord:
    """One environment of a build: its maps and its samples (what a shard stores per env)."""

    env_seed: int
    occupied: np.ndarray      # (H, W) bool, as generated
    free: np.ndarray          # (H, W) bool, inflated by the robot radius
    samples: list[Sample]


# ---------------------------------------------------------------------------------- hashing / io

def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------- shards

def _pack(maps: np.ndarray) -> np.ndarray:
    return np.packbits(np.asarray(maps, dtype=bool), axis=-1)


def _unpack(packed: np.ndarray, width: int) -> np.ndarray:
    return np.unpackbits(packed, axis=-1, count=width).view(bool)


def write_shard(path: str | os.PathLike, envs: Sequence[EnvRecord], meta: dict) -> str:
    """Write ``envs`` as one shard file atomically; return the file's sha256."""
    path = Path(path)
    if not envs:
        raise DatasetError(f"{path}: a shard needs at least one environment")
    shape = envs[0].free.shape
    samples = [(k, s) for k, e in enumerate(envs) for s in e.samples]
    for e in envs:
        if e.free.shape != shape or e.occupied.shape != shape:
            raise DatasetError(f"{path}: all maps of a shard must share one shape")
    paths = [np.asarray(s.path, dtype=np.float32).reshape(-1, 2) for _, s in samples]
    offsets = np.zeros(len(samples) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(p) for p in paths])
    masks = np.zeros((len(samples),) + shape, dtype=bool)
    for i, (_, s) in enumerate(samples):
        masks[i] = s.mask
    arrays = {
        "meta": np.array(json.dumps(meta, sort_keys=True)),
        "env_seed": np.array([e.env_seed for e in envs], dtype=np.int64),
        "occupied": _pack(np.stack([e.occupied for e in envs])),
        "occupied_inflated": _pack(np.stack([~e.free for e in envs])),
        "sample_env": np.array([k for k, _ in samples], dtype=np.int32),
        "start": np.array([s.start for _, s in samples], dtype=np.float32).reshape(-1, 2),
        "goal": np.array([s.goal for _, s in samples], dtype=np.float32).reshape(-1, 2),
        "length_anyangle": np.array([s.length_anyangle for _, s in samples], dtype=np.float64),
        "length_8conn": np.array([s.length_8conn for _, s in samples], dtype=np.float64),
        "path_xy": np.concatenate(paths) if paths else np.zeros((0, 2), dtype=np.float32),
        "path_offsets": offsets,
        "mask": _pack(masks),
    }
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    digest = file_sha256(tmp)
    os.replace(tmp, path)
    return digest


class ShardData:
    """A decoded shard: small arrays in full, maps and masks still bit-packed (unpacked per item)."""

    def __init__(self, path: Path, arrays: dict[str, np.ndarray]) -> None:
        self.path = path
        self.meta = json.loads(str(arrays["meta"]))
        self.env_seed = arrays["env_seed"]
        self.occupied = arrays["occupied"]
        self.occupied_inflated = arrays["occupied_inflated"]
        self.sample_env = arrays["sample_env"]
        self.start = arrays["start"]
        self.goal = arrays["goal"]
        self.length_anyangle = arrays["length_anyangle"]
        self.length_8conn = arrays["length_8conn"]
        self.path_xy = arrays["path_xy"]
        self.path_offsets = arrays["path_offsets"]
        self.mask = arrays["mask"]
        self.height = int(self.meta["shape"][0])
        self.width = int(self.meta["shape"][1])
        n = len(self.sample_env)
        ok = (self.mask.shape[0] == n and len(self.start) == n and len(self.goal) == n
              and len(self.path_offsets) == n + 1 and self.occupied.shape[0] == len(self.env_seed)
              and self.occupied.shape[1] == self.height and self.path_offsets[-1] == len(self.path_xy))
        if not ok:
            raise DatasetError(f"{path}: shard arrays have inconsistent lengths")

    def __len__(self) -> int:
        return len(self.sample_env)

    def free_map(self, env_index: int) -> np.ndarray:
        """(H, W) bool inflated free map of environment ``env_index`` of this shard."""
        return ~_unpack(self.occupied_inflated[env_index], self.width)

    def raw_occupied(self, env_index: int) -> np.ndarray:
        return _unpack(self.occupied[env_index], self.width)

    def sample(self, i: int) -> Sample:
        k = int(self.sample_env[i])
        a, b = self.path_offsets[i], self.path_offsets[i + 1]
        return Sample(
            free=self.free_map(k),
            start=self.start[i].astype(np.float64),
            goal=self.goal[i].astype(np.float64),
            path=self.path_xy[a:b].astype(np.float64),
            mask=_unpack(self.mask[i], self.width),
            length_anyangle=float(self.length_anyangle[i]),
            length_8conn=float(self.length_8conn[i]),
            env_seed=int(self.env_seed[k]),
        )


def read_shard(path: str | os.PathLike, sha256: str | None = None) -> ShardData:
    """Decode a shard file; with ``sha256`` the file must match it. Damage -> DatasetError."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: shard file is missing")
    if sha256 is not None and file_sha256(path) != sha256:
        raise DatasetError(f"{path}: shard is corrupt (sha256 differs from the manifest)")
    try:
        # Read each member whole through zipfile, which checks its CRC-32 at the end of the
        # member (np.load reads exact byte counts and can stop short of that check).
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            missing = [m for m in SHARD_MEMBERS if m + ".npy" not in names]
            if missing:
                raise DatasetError(f"{path}: shard lacks members {missing}")
            arrays = {m: np.lib.format.read_array(io.BytesIO(zf.read(m + ".npy")), allow_pickle=False)
                      for m in SHARD_MEMBERS}
        return ShardData(path, arrays)
    except DatasetError:
        raise
    except (zipfile.BadZipFile, zlib.error, ValueError, KeyError, EOFError, OSError) as e:
        raise DatasetError(f"{path}: shard is corrupt or unreadable ({type(e).__name__}: {e})") from None


# ---------------------------------------------------------------------------------- manifest

@contextlib.contextmanager
def manifest_lock(root: Path) -> Iterator[None]:
    """Exclusive lock for read-modify-write of the manifest (several builders, one folder)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: one builder per folder
        yield
        return
    with open(root / ".manifest.lock", "a+") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def read_manifest(root: str | os.PathLike) -> dict | None:
    """The manifest of dataset folder ``root``, or None when it has none."""
    p = Path(root) / MANIFEST
    if not p.is_file():
        return None
    try:
        man = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise DatasetError(f"{p}: manifest is unreadable ({e})") from None
    if not isinstance(man, dict) or man.get("format") != FORMAT_NAME:
        raise DatasetError(f"{p}: not a {FORMAT_NAME} manifest")
    if man.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{p}: format version {man.get('format_version')} is not supported "
                           f"(this cprpn reads version {FORMAT_VERSION})")
    if not isinstance(man.get("shards"), dict) or not isinstance(man.get("params"), dict):
        raise DatasetError(f"{p}: manifest lacks 'params' or 'shards'")
    return man


def write_manifest(root: str | os.PathLike, manifest: dict) -> None:
    _atomic_write_bytes(Path(root) / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True).encode())
