"""What the scheduler alone does to a single-thread query beside busy processes: the floor under
``cprpn bench --contention`` ratios.

A fixed piece of single-thread CPU work (a numba loop over 1 MB, no allocation, no I/O, no
threads) is timed quiet, beside N processes that each keep one core busy (the bench's own
:class:`~cprpn.bench.contention.Contention`), and quiet again; medians per task length. No
planner can do better under load than pure computation of the same length, so the busy / quiet
ratio of a row is the floor for any query that long on this machine (README "Under load").

    python benchmarks/bench_contention_floor.py                  # 2 busy processes, 31 reps
    python benchmarks/bench_contention_floor.py --busy 1 --ms 5 25
"""
from __future__ import annotations

import argparse
import time

import numba as nb
import numpy as np

from cprpn.bench.contention import Contention


@nb.njit(cache=True)
def _work(a: np.ndarray, rounds: int) -> float:
    s = 0.0
    for _ in range(rounds):
        for i in range(a.size):
            s += a[i] * 1.0000001
    return s


def _rounds_for(a: np.ndarray, ms: float) -> int:
    """Rounds of _work that take ``ms`` quiet (calibrated once)."""
    _work(a, 1)
    t = time.perf_counter()
    _work(a, 20)
    return max(1, int(round(ms / 1000.0 / ((time.perf_counter() - t) / 20))))


def _medians(a: np.ndarray, rounds: dict[float, int], reps: int, gap_s: float) -> dict[float, float]:
    out = {}
    for ms, n in rounds.items():
        times = []
        for _ in range(reps):
            t = time.perf_counter()
            _work(a, n)
            times.append(time.perf_counter() - t)
            time.sleep(gap_s)  # a query loop, not one long job
        out[ms] = float(np.median(times))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ms", type=float, nargs="+", default=[2, 5, 10, 25, 50, 100], help="task lengths (quiet)")
    ap.add_argument("--busy", type=int, default=2, help="busy processes beside the task")
    ap.add_argument("--reps", type=int, default=31, help="repetitions per task length and phase")
    ap.add_argument("--gap-ms", type=float, default=2.0, help="sleep between two repetitions")
    args = ap.parse_args()

    a = np.random.default_rng(0).random(1 << 17)  # 1 MB of float64: stays in cache
    rounds = {ms: _rounds_for(a, ms) for ms in args.ms}
    gap = args.gap_ms / 1000.0
    quiet1 = _medians(a, rounds, args.reps, gap)
    with Contention(args.busy):
        time.sleep(0.5)
        busy = _medians(a, rounds, args.reps, gap)
    quiet2 = _medians(a, rounds, args.reps, gap)
    print(f"single-thread CPU task beside {args.busy} busy process(es), medians of {args.reps} (ms)")
    print("| task | quiet (before) | busy | quiet (after) | busy / quiet |")
    print("|---|---|---|---|---|")
    for ms in args.ms:
        q = (quiet1[ms] + quiet2[ms]) / 2
        print(f"| {ms:g} ms | {1000 * quiet1[ms]:.2f} | {1000 * busy[ms]:.2f} | {1000 * quiet2[ms]:.2f} | "
              f"{busy[ms] / q:.2f}x |")


if __name__ == "__main__":
    main()
