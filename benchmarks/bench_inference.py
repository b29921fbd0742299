"""CP-RPN inference and training cost on this machine.

Times every inference backend of cprpn.models.export.InferenceSession on one 1 x 2 x S x S
input (default: the "cpu" config, 480 x 480, 2 threads), round-robin so that all backends see
the same background load, and prints medians and ratios to eager. torch.compile runs in a
subprocess with a time limit (its first call compiles for minutes on 2 cores). Then prints
parameters and forward+backward time of a batch of 2 at S x S (the training cost) per config.

    .venv/bin/python benchmarks/bench_inference.py                     # everything
    .venv/bin/python benchmarks/bench_inference.py --configs cpu cpu-fast --no-compile
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

from cprpn.models import InferenceSession, build_model
from cprpn.models.export import BACKENDS


def cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) jiffies from /proc/stat: on a VM, stolen time inflates every timing."""
    try:
        with open("/proc/stat") as fh:
            vals = [int(v) for v in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (vals[7] if len(vals) > 7 else 0), sum(vals[:8])


def steal_since(t0: tuple[int, int] | None) -> str:
    t1 = cpu_ticks()
    if t0 is None or t1 is None or t1[1] == t0[1]:
        return "steal n/a"
    return f"hypervisor steal {100.0 * (t1[0] - t0[0]) / (t1[1] - t0[1]):.0f} %"


def make_input(size: int, batch: int = 1, seed: int = 0, channels: int = 2) -> np.ndarray:
    """A forest-like input: random discs as obstacles, start/goal squares in the context (and,
    for hint models, the hint channel of that map)."""
    from cprpn.data.hint import corridor_hint

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:size, :size]
    x = np.zeros((batch, channels, size, size), np.float32)
    for b in range(batch):
        free = np.ones((size, size), bool)
        for cx, cy in rng.uniform(0, size, (int(60 * (size / 480) ** 2) + 1, 2)):
            free &= (xx - cx) ** 2 + (yy - cy) ** 2 > (size / 32) ** 2
        x[b, 0] = free
        x[b, 1, 8:40, 8:40] = -1.0
        x[b, 1, -40:-8, -40:-8] = 1.0
        if channels == 3:
            x[b, 2] = corridor_hint(free, (24.0, 24.0), (size - 25.0, size - 25.0))
    return x


def time_backends(config: str, size: int, backends: list[str], reps: int,
                  seed: int = 0) -> dict[str, dict]:
    """Median/min latency (s) of predict_proba per backend, interleaved round-robin."""
    torch.manual_seed(seed)
    model = build_model(config).eval()
    x = make_input(size, channels=model.config.in_chans)[0]
    cache = tempfile.mkdtemp(prefix="cprpn-bench-")
    sessions, out, ref = {}, {}, None
    for b in backends:
        t0 = time.perf_counter()
        try:
            sess = InferenceSession(model, b, cache_dir=cache)
            p = sess.predict_proba(x)  # builds/traces/exports
            p = sess.predict_proba(x)
        except Exception as exc:  # report, keep benchmarking the others
            out[b] = {"error": f"{type(exc).__name__}: {str(exc)[:200]}"}
            continue
        ref = p if ref is None else ref
        sessions[b] = sess
        out[b] = {"setup_s": time.perf_counter() - t0, "max_abs_diff": float(np.abs(p - ref).max()),
                  "times": []}
    for _ in range(reps):
        for b, sess in sessions.items():
            t = time.perf_counter()
            sess.predict_proba(x)
            out[b]["times"].append(time.perf_counter() - t)
    for b in sessions:
        ts = out[b].pop("times")
        out[b].update(median_s=statistics.median(ts), min_s=min(ts))
    return out


def time_compile(config: str, size: int, reps: int, threads: int, timeout: int) -> dict:
    """torch.compile in a subprocess so that a slow compile can be cut off; returns its result
    and, under "reference", inference_mode timed interleaved with it in that process."""
    cmd = [sys.executable, __file__, "--only-compile", "--configs", config, "--size", str(size),
           "--reps", str(reps), "--threads", str(threads)]
    t0 = time.perf_counter()
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"compile + {reps} runs took over {timeout} s"}
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if res.returncode != 0 or not lines:
        return {"error": (res.stderr.strip().splitlines() or ["failed"])[-1][:200]}
    both = json.loads(lines[-1])
    got = both.get("compile", {"error": "no result"})
    got["reference"] = both.get("inference_mode", {})
    got["wall_s"] = time.perf_counter() - t0
    return got


def train_cost(config: str, size: int, reps: int) -> tuple[int, float, float]:
    """(params, median s, min s) of forward + backward of a batch of 2 in train mode."""
    torch.manual_seed(0)
    model = build_model(config).train()
    x = torch.from_numpy(make_input(size, batch=2, channels=model.config.in_chans))
    target = torch.randint(0, 2, (2, size, size))
    ts = []
    for i in range(reps + 1):
        model.zero_grad(set_to_none=True)
        t = time.perf_counter()
        loss = torch.nn.functional.cross_entropy(model(x), target)
        loss.backward()
        if i:  # the first pass warms up allocators and caches
            ts.append(time.perf_counter() - t)
    params = sum(p.numel() for p in model.parameters())
    return params, statistics.median(ts), min(ts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", nargs="+", default=["cpu"], help="configs timed for inference")
    ap.add_argument("--train-configs", nargs="+", default=None,
                    help="configs timed for training (default: --configs + tiny)")
    ap.add_argument("--size", type=int, default=480)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--train-reps", type=int, default=5)
    ap.add_argument("--backends", nargs="+", default=[b for b in BACKENDS if b != "compile"])
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--compile-timeout", type=int, default=900)
    ap.add_argument("--only-compile", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))

    if args.only_compile:  # compile interleaved with inference_mode, its same-process reference
        res = time_backends(args.configs[0], args.size, ["inference_mode", "compile"], args.reps)
        print(json.dumps(res))
        return 0

    print(f"torch {torch.__version__}, {args.threads} threads, input 1xCx{args.size}x{args.size} "
          f"(C = the config's in_chans), "
          f"{args.reps} interleaved reps; load average {os.getloadavg()[0]:.2f}")
    for config in args.configs:
        ticks = cpu_ticks()
        res = time_backends(config, args.size, args.backends, args.reps)
        if not args.no_compile:
            res["compile"] = time_compile(config, args.size, args.reps, args.threads,
                                          args.compile_timeout)
        base = res.get("eager", {}).get("median_s")
        print(f"\n[{config}] inference latency (predict_proba, incl. pad + softmax; "
              f"{steal_since(ticks)})")
        print(f"  {'backend':15s} {'median ms':>10s} {'min ms':>8s} {'vs eager':>9s} "
              f"{'setup s':>8s} {'max |dp|':>9s}")
        for b, r in res.items():
            if "error" in r:
                print(f"  {b:15s} unavailable: {r['error']}")
                continue
            ratio = f"{r['median_s'] / base:8.2f}x" if base else "      -"
            diff = f"{r['max_abs_diff']:9.1e}" if "max_abs_diff" in r else "        -"
            print(f"  {b:15s} {r['median_s'] * 1e3:10.1f} {r['min_s'] * 1e3:8.1f} {ratio} "
                  f"{r.get('setup_s', float('nan')):8.1f} {diff}")
            ref = r.get("reference", {})
            if "median_s" in ref:
                print(f"  {'':15s} (its subprocess: inference_mode median "
                      f"{ref['median_s'] * 1e3:.1f} ms, min {ref['min_s'] * 1e3:.1f} ms; "
                      f"compile is {r['median_s'] / ref['median_s']:.2f}x that)")
    print(f"\ntraining cost: forward + backward, batch 2 at {args.size} x {args.size}, "
          f"{args.train_reps} reps")
    for config in args.train_configs or list(dict.fromkeys(args.configs + ["tiny"])):
        ticks = cpu_ticks()
        params, med, best = train_cost(config, args.size, args.train_reps)
        print(f"  {config:14s} params {params / 1e6:6.3f} M   median {med:6.3f} s   "
              f"min {best:6.3f} s   ({steal_since(ticks)})")
    print(f"load average at end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
