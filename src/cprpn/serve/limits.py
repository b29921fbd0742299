"""The HTTP service's limits: one home for every bound a request can hit.

Why bounds at all: the service plans for whoever reaches it, so an upload, a map or a query must
not be able to take the machine (memory, cores, time) from everyone else. Each limit answers with
a 4xx (too big, too many pixels) or a 503 with Retry-After (busy, too slow), never a crash.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

from cprpn.errors import ConfigError

DEFAULT_MAX_UPLOAD_BYTES = 16 * 1024 * 1024  # a 4 Mpx PGM is 4 MB; PNG/.map are smaller
DEFAULT_MAX_MAP_PIXELS = 4_000_000           # 2000 x 2000: the largest shared map is 1 Mpx
DEFAULT_REQUEST_TIMEOUT_S = 30.0             # queueing + planning, per request
DEFAULT_QUEUE_PER_WORKER = 8                 # requests admitted per worker before 503
DEFAULT_RETRY_AFTER_S = 1                    # what a 503 tells the client to wait
DEFAULT_MAX_UPLOADED_MAPS = 64               # uploads kept in memory (oldest dropped first)
DEFAULT_INFLATED_CACHE = 16                  # (map, robot radius) grids kept inflated
from cprpn.maps.grid import MAX_ROBOT_RADIUS_M  # noqa: F401,E402 (re-export: one home, maps.grid)


def default_workers() -> int:
    """Planning threads: one per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class Limits:
    """Bounds of one service instance; every field has the default above."""

    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES  # request body size, uploads included
    max_map_pixels: int = DEFAULT_MAX_MAP_PIXELS      # width x height of any map served
    request_timeout_s: float = DEFAULT_REQUEST_TIMEOUT_S  # then 503 + Retry-After
    workers: int = field(default_factory=default_workers)  # planning threads
    max_pending: int | None = None                    # admitted requests; None: workers x 8
    retry_after_s: int = DEFAULT_RETRY_AFTER_S
    max_uploaded_maps: int = DEFAULT_MAX_UPLOADED_MAPS
    inflated_cache: int = DEFAULT_INFLATED_CACHE

    def __post_init__(self) -> None:
        for name in ("max_upload_bytes", "max_map_pixels", "workers", "retry_after_s",
                     "max_uploaded_maps", "inflated_cache"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name} must be a positive integer, got {v!r}")
        if not (self.request_timeout_s > 0):
            raise ConfigError(f"request_timeout_s must be positive, got {self.request_timeout_s!r}")
        if self.max_pending is not None and (not isinstance(self.max_pending, int)
                                             or self.max_pending < 1):
            raise ConfigError(f"max_pending must be a positive integer, got {self.max_pending!r}")

    @property
    def pending(self) -> int:
        """Requests admitted at once (running + waiting for a worker)."""
        return self.max_pending if self.max_pending is not None else \
            self.workers * DEFAULT_QUEUE_PER_WORKER


class LimitExceeded(ValueError):
    """An upload or a map is larger than the service accepts (answered with 413)."""
