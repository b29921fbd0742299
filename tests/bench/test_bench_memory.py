"""cprpn.bench.memory: the per-solve peak it reports follows a known allocation."""
from __future__ import annotations

import numpy as np

from cprpn.bench.memory import MemoryProbe


def test_probe_measures_the_peak_of_one_call_not_the_process() -> None:
    probe = MemoryProbe()
    assert probe.mode in ("vmhwm", "ru_maxrss")
    token = probe.before()
    block = np.ones(48 * 2**20 // 8)  # 48 MB, every page touched
    peak = probe.after(token)
    del block
    if probe.mode == "vmhwm":  # exact per call; the fallback is per method and monotone
        assert 44 <= peak <= 60, peak
        token = probe.before()
        assert probe.after(token) < 8  # the high-water mark was reset: the earlier block is gone
    else:
        assert peak >= 0
    assert probe.rss_mb() is None or probe.rss_mb() > 0
