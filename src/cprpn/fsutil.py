"""Atomic file writes: the one home for "write to a temporary name, fsync, rename into place".

Why: a run killed mid-write (Ctrl-C, OOM, power loss) must never leave a half-written checkpoint,
shard, report or picture behind under the real name; readers then see either the old file or the
new one. Every module that writes a result goes through these helpers.
"""
from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO


def _named(e: OSError, path: Path) -> OSError:
    """``e`` about the file the caller asked for, not the temporary name beside it (which means
    nothing to a user and is gone by the time they read the message)."""
    return OSError(e.errno, f"cannot write {path} ({e.strerror or type(e).__name__})")


def _umask_mode() -> int:
    """0o666 minus the process umask: the mode a plain ``open(path, "w")`` would give."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[BinaryIO]:
    """Open a temporary file beside ``path``; on a clean exit fsync it and rename it to ``path``.

    On an exception the temporary file is removed and ``path`` is left untouched. Parent folders
    are created. ``mode`` is "wb" or "w" (text, UTF-8).
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open supports modes 'wb' and 'w', got {mode!r}")
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise _named(e, path) from None
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": "utf-8"})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _umask_mode())  # mkstemp makes 0600 files
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise _named(e, path) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` for writers that need a file name (np.savez,
    matplotlib, PIL); renamed to ``path`` on a clean exit, removed on an exception.

    The temporary name keeps ``path``'s suffix so format detection by extension still works.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    except OSError as e:
        raise _named(e, path) from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, _umask_mode())  # mkstemp makes 0600 files
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write(path: str | os.PathLike, data: bytes | str) -> Path:
    """Write ``data`` (bytes, or str as UTF-8) to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
    return Path(path)


def atomic_write_json(path: str | os.PathLike, obj: Any, **dumps_kwargs: Any) -> Path:
    """``json.dumps(obj)`` written atomically, with a trailing newline (indent 1 by default)."""
    dumps_kwargs.setdefault("indent", 1)
    return atomic_write(path, json.dumps(obj, **dumps_kwargs) + "\n")


def cache_dir(kind: str) -> Path:
    """Where cprpn caches what it can recompute (``kind``: "onnx", "curves", ...):
    $CPRPN_CACHE/kind, else ~/.cache/cprpn/kind when writable, else a temporary folder."""
    root = os.environ.get("CPRPN_CACHE")
    if root:
        return Path(root) / kind
    home = Path.home() / ".cache" / "cprpn"
    try:
        home.mkdir(parents=True, exist_ok=True)
        if os.access(home, os.W_OK):
            return home / kind
    except OSError:
        pass
    return Path(tempfile.gettempdir()) / "cprpn-cache" / kind
