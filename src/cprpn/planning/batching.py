"""Group concurrent network forwards into one batched forward (a service's many requests).

Why: each request's forward is a (C, h, w) tensor through the same network; on a machine whose
cores would otherwise idle between small forwards, one (B, C, h, w) forward can cost less than B
single ones. Inputs of the same shape that arrive within ``window_s`` of the first are batched
(at most ``max_batch``); the first caller of a group waits the window and runs the forward, the
others wait for its result. No thread of its own: the callers do the work. Each caller can read
the size of its batch and how long it waited (:meth:`ForwardBatcher.last`), per thread.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

DEFAULT_WINDOW_S = 0.004
DEFAULT_MAX_BATCH = 8


class _Group:
    """Inputs of one shape collected during one window, and their results."""

    def __init__(self) -> None:
        self.inputs: list[np.ndarray] = []
        self.outputs: np.ndarray | None = None
        self.started = 0.0               # when the batch's forward began (perf_counter)
        self.error: BaseException | None = None
        self.full = threading.Event()   # max_batch reached: the leader need not wait the window
        self.done = threading.Event()


class ForwardBatcher:
    """``batcher(x)`` for a (C, h, w) input returns ``run(batch)[i]`` of the batch it joined,
    ``run`` mapping (B, C, h, w) to (B, ...) (e.g. ``InferenceSession.predict_proba``)."""

    def __init__(self, run: Callable[[np.ndarray], np.ndarray], window_s: float = DEFAULT_WINDOW_S,
                 max_batch: int = DEFAULT_MAX_BATCH) -> None:
        if not (window_s >= 0) or max_batch < 1:
            raise ValueError(f"window_s must be >= 0 and max_batch >= 1, got {window_s}, {max_batch}")
        self.run, self.window_s, self.max_batch = run, float(window_s), int(max_batch)
        self._open: dict[tuple, _Group] = {}
        self._lock = threading.Lock()
        self._local = threading.local()

    def last(self) -> dict:
        """The calling thread's last batch: {"size": n, "wait_s": seconds before its forward}."""
        return dict(getattr(self._local, "last", {"size": 0, "wait_s": 0.0}))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        key = (x.shape, x.dtype.str)
        with self._lock:
            group = self._open.get(key)
            leader = group is None
            if leader:
                group = self._open[key] = _Group()
            index = len(group.inputs)
            group.inputs.append(x)
            if len(group.inputs) >= self.max_batch:
                self._open.pop(key, None)  # closed: the next caller starts a new group
                group.full.set()
        if leader:
            group.full.wait(self.window_s)
            with self._lock:
                if self._open.get(key) is group:
                    del self._open[key]
            group.started = time.perf_counter()
            try:
                group.outputs = self.run(np.stack(group.inputs))
            except BaseException as e:  # every member of the batch sees the failure
                group.error = e
            finally:
                group.done.set()
        else:
            group.done.wait()
        self._local.last = {"size": len(group.inputs), "wait_s": max(0.0, group.started - t0)}
        if group.error is not None:
            raise group.error
        return group.outputs[index]
