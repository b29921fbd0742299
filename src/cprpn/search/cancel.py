"""Cancelling long kernels: a one-byte flag that a numba kernel polls while it runs.

Why a flag and not a callback: numba kernels cannot call Python cheaply, and the work that
scales with the map (a flood of a whole free space, a thinning pass, a skeleton's Dijkstra) must
still stop at a deadline. The kernels that poll run with ``nogil=True``, so another thread (the
deadline watchdog of :mod:`cprpn.planning.stop`) can set the flag while they work. A kernel that
sees it returns early; its Python wrapper raises :class:`Interrupted`.
"""
from __future__ import annotations

import numpy as np

NO_FLAG = np.zeros(1, np.uint8)  # never set: the flag of a search without a deadline
POLL_MASK = 4095                 # kernels look at the flag once every POLL_MASK + 1 steps


class Interrupted(Exception):
    """A search was cancelled through its flag before it could finish."""

    def __init__(self, stage: str = "") -> None:
        super().__init__(f"the time limit ran out during {stage}" if stage else "the time limit ran out")
        self.stage = stage


def raise_if_set(flag: np.ndarray | None, stage: str) -> None:
    """After a polling kernel returned: raise :class:`Interrupted` when the flag stopped it."""
    if flag is not None and flag[0]:
        raise Interrupted(stage)
