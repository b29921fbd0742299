"""How CP-RPN inference time and peak memory grow with the map side.

Each size runs in its own subprocess under an address-space limit (--mem-limit-gib), so that a
size that would need more memory than allowed fails with an allocation error instead of pushing
a shared machine into swap or the OOM killer. ``peak`` is the process's peak resident set
(VmHWM) during the forwards: cprpn.bench.memory.MemoryProbe resets the high-water mark once the
model is loaded and the input built, so the map generator's own peak is not counted; ``base`` is
the resident set at that point. The input is a dense forest of that side (obstacles scaled with
the side; inference cost does not depend on the content) with start and goal near opposite
corners. The shipped "cpu" weights, InferenceSession's default backend, 1 intra-op thread.

``--cap N`` overrides ModelConfig.deform_max_side (the deformable key-grid cap) for the run;
``--cap 1000000`` reproduces the uncapped, quadratic behaviour for a before/after comparison.
``est`` is cprpn.models.memory.estimate_peak_bytes for that input; ``est/meas`` compares it with
the measured peak. The guard is disabled inside the benchmark (it measures what would happen).

    python benchmarks/bench_scaling_inference.py                       # 480 960 1920 3840
    python benchmarks/bench_scaling_inference.py --sizes 480 960 --cap 1000000 --reps 3
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

MiB = 2 ** 20


def make_problem(size: int, seed: int = 0):
    """(free mask, start, goal) on a dense forest of side ``size`` (robot radius 0.1 m)."""
    import numpy as np

    from cprpn.maps.forest import random_forest

    free = ~random_forest(seed, "dense", size_px=size).inflate().occupied

    def near(r: int, c: int) -> tuple[float, float]:
        rows, cols = np.nonzero(free)
        i = int(np.argmin((rows - r) ** 2 + (cols - c) ** 2))
        return float(cols[i]), float(rows[i])  # (x, y)

    m = max(4, size // 24)
    return free, near(m, m), near(size - 1 - m, size - 1 - m)


def child(size: int, reps: int, cap: int | None, threads: int) -> dict:
    """Run in the subprocess: load, build the input, time ``reps`` forwards, report peaks."""
    import statistics
    import time

    import torch

    torch.set_num_threads(threads)
    from cprpn.bench.memory import MemoryProbe
    from cprpn.data.encoding import encode_input
    from cprpn.models.checkpoint import default_weights_path, load_checkpoint, model_from_checkpoint
    from cprpn.models.export import InferenceSession
    from cprpn.models.memory import estimate_peak_bytes

    ck = load_checkpoint(default_weights_path())
    if cap is not None:
        ck["config"] = {**ck["config"], "deform_max_side": cap}
    model = model_from_checkpoint(ck)
    free, start, goal = make_problem(size)
    x = encode_input(free, start, goal)
    del free
    probe = MemoryProbe()
    sess = InferenceSession(model, max_bytes=2 ** 62)
    base_kb = probe.before()  # resets VmHWM; resident kB of model + input
    times = []
    for _ in range(reps + 1):  # the first call is the warm-up (caches, allocator)
        t0 = time.perf_counter()
        sess.predict_proba(x)
        times.append(time.perf_counter() - t0)
    return {"size": size, "first_s": times[0],
            "median_s": statistics.median(times[1:]) if reps else times[0],
            "base_bytes": base_kb * 1024, "mem_mode": probe.mode,
            "peak_bytes": int(base_kb * 1024 + probe.after(base_kb) * 2 ** 20),
            "est_bytes": estimate_peak_bytes(model.config, size, size)}


def run_size(size: int, reps: int, cap: int | None, threads: int, mem_limit: float,
             timeout: float) -> dict:
    """One size in a fresh interpreter under RLIMIT_AS; errors come back as text."""
    code = ("import json, resource, sys; sys.path.insert(0, %r); "
            "resource.setrlimit(resource.RLIMIT_AS, (%d, %d)); "
            "import bench_scaling_inference as b; "
            "print(json.dumps(b.child(%d, %d, %r, %d)))"
            % (os.path.dirname(os.path.abspath(__file__)), int(mem_limit), int(mem_limit),
               size, reps, cap, threads))
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"size": size, "error": f"over the {timeout:.0f} s time limit"}
    if p.returncode != 0:
        last = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"size": size, "error": f"exit {p.returncode}: {last[:120]}"}
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[480, 960, 1920, 3840])
    ap.add_argument("--reps", type=int, default=5, help="timed runs per size after a warm-up "
                    "(sizes >= 1920 use at most 2)")
    ap.add_argument("--cap", type=int, default=None,
                    help="override deform_max_side (1000000 = uncapped, the old behaviour)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--mem-limit-gib", type=float, default=12.0,
                    help="address-space limit per size subprocess")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per size")
    ap.add_argument("--json", default=None, help="also write the rows here")
    args = ap.parse_args(argv)
    rows = []
    print(f"# shipped cpu weights, {args.threads} thread(s), cap "
          f"{'checkpoint' if args.cap is None else args.cap}; shared machine: timings are noisy")
    print(f"{'side':>6} {'first s':>8} {'median s':>9} {'base MiB':>9} {'peak MiB':>9} "
          f"{'est MiB':>8} {'est/meas':>8}")
    for s in args.sizes:
        reps = min(args.reps, 2) if s >= 1920 else args.reps
        r = run_size(s, reps, args.cap, args.threads, args.mem_limit_gib * 2 ** 30, args.timeout)
        rows.append(r)
        if "error" in r:
            print(f"{s:>6} {r['error']}")
        else:
            print(f"{s:>6} {r['first_s']:8.3f} {r['median_s']:9.3f} {r['base_bytes'] / MiB:9.0f} "
                  f"{r['peak_bytes'] / MiB:9.0f} {r['est_bytes'] / MiB:8.0f} "
                  f"{r['est_bytes'] / r['peak_bytes']:8.2f}", flush=True)
    if args.json:
        from cprpn.fsutil import atomic_write_json  # imported late: importing cprpn sets OMP_WAIT_POLICY

        atomic_write_json(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
