"""Peak memory of one solve, for the bench's ``mem_peak_mb`` / ``mem_build_mb`` columns.

``mem_peak_mb`` is the peak resident-set growth during one solve, measured by resetting the
kernel's high-water mark (``/proc/self/clear_refs`` = 5) before the call and reading
``VmHWM - VmRSS(before)`` after it; it covers numpy, numba, OMPL and torch alike (a tracemalloc
figure would miss native allocations). Where that interface is missing it falls back to the growth
of ``getrusage(RUSAGE_SELF).ru_maxrss`` since the method was built (a per-method, monotone figure);
``mem_mode`` in each record says which. ``mem_build_mb`` is the resident growth from building the
planner (model weights etc.). ``mem_rss_peak_mb`` is the whole process's resident peak during
the solve (what a machine must hold for it).
"""
from __future__ import annotations

import sys


def _proc_status_kb(*keys: str) -> dict[str, int]:
    out = {}
    with open("/proc/self/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            if k in keys:
                out[k] = int(v.split()[0])
    return out


class MemoryProbe:
    """Peak resident growth of one call: ``token = probe.before(); call(); probe.after(token)``.

    ``mode`` is "vmhwm" (exact per call) or "ru_maxrss" (fallback, see the module docstring).
    """

    def __init__(self) -> None:
        self.mode = "vmhwm"
        try:
            self._reset()
            _proc_status_kb("VmHWM", "VmRSS")["VmHWM"]
        except (OSError, KeyError, ValueError):
            self.mode = "ru_maxrss"
        self._base_maxrss = self._maxrss_kb()

    @staticmethod
    def _reset() -> None:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")

    @staticmethod
    def _maxrss_kb() -> int:
        import resource

        r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return r // 1024 if sys.platform == "darwin" else r

    def rss_mb(self) -> float | None:
        """Current resident set (MB), None where /proc is missing."""
        try:
            return _proc_status_kb("VmRSS")["VmRSS"] / 1024.0
        except (OSError, KeyError):
            return None

    def mark_build(self) -> None:
        """Start the fallback mode's baseline here (after a planner was built)."""
        self._base_maxrss = self._maxrss_kb()

    def before(self) -> int:
        """Call right before the measured call; pass the token to :meth:`after`."""
        if self.mode == "vmhwm":
            self._reset()
            return _proc_status_kb("VmRSS")["VmRSS"]
        return self._base_maxrss

    def after(self, token: int) -> float:
        """Peak growth (MB) since :meth:`before` returned ``token``."""
        if self.mode == "vmhwm":
            return max(0, _proc_status_kb("VmHWM")["VmHWM"] - token) / 1024.0
        return max(0, self._maxrss_kb() - token) / 1024.0

    def peak_rss_mb(self) -> float:
        """The process's whole resident peak (MB) since :meth:`before` (``mem_rss_peak_mb``:
        interpreter, libraries, model, map and the solve together); "ru_maxrss" mode: since start."""
        if self.mode == "vmhwm":
            return _proc_status_kb("VmHWM")["VmHWM"] / 1024.0
        return self._maxrss_kb() / 1024.0
