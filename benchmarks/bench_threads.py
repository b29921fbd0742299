"""CP-RPN inference latency on a 480² forest (the shipped weights' view of it) vs thread settings,
quiet and beside busy processes.

Why: a robot computer is never idle. OpenMP threads that spin while waiting (the default policy)
or a second intra-op thread that has to wait for a core held by another process can turn a
100 ms forward into seconds. Each configuration runs in its own interpreter, because
OMP_WAIT_POLICY is read when the OpenMP runtime starts (before torch is imported) and torch's
inter-op pool can only be sized before its first parallel call:

- intra-op threads: 1 or 2 (``torch.set_num_threads``, OMP_NUM_THREADS to match);
- OMP_WAIT_POLICY: unset (libgomp's default: spin for a while, then sleep) or PASSIVE;
- inter-op threads: 1 in every configuration (``torch.set_num_interop_threads(1)``).

"busy" runs each configuration beside N processes of ``while True: pass`` that this script
starts itself; they stop themselves after --busy-max-s seconds and are killed in ``finally``.
The shipped weights, InferenceSession's default backend, one dense forest, warm-up excluded;
median and p90 of --reps forwards (or as many as fit in --budget-s). The machine is shared and
its speed drifts: compare rows of one run only.

    python benchmarks/bench_threads.py                  # 2 x 2 configurations, quiet and busy
    python benchmarks/bench_threads.py --reps 30 --busy 2
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

_CHILD = """
import json, statistics, sys, time
import torch
threads, reps, budget = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
torch.set_num_threads(threads)
torch.set_num_interop_threads(1)
sys.path.insert(0, sys.argv[4])
from bench_scaling_inference import make_problem
from cprpn.planning.predictor import Predictor
from cprpn.planning.problem import Problem
pred = Predictor(threads=0)  # keep the threads set above
sess = pred.session
free, start, goal = make_problem(480)
x = pred.encode(pred.view(Problem(free, start, goal, resolution=0.05)))  # what planning feeds it
for _ in range(2):
    sess.predict_proba(x)
times, t_end = [], time.perf_counter() + budget
while len(times) < reps and (len(times) < 3 or time.perf_counter() < t_end):
    t0 = time.perf_counter()
    sess.predict_proba(x)
    times.append(time.perf_counter() - t0)
times.sort()
print(json.dumps({"n": len(times), "median": statistics.median(times),
                  "p90": times[min(len(times) - 1, int(0.9 * len(times)))],
                  "threads": torch.get_num_threads(),
                  "interop": torch.get_num_interop_threads()}))
"""

_BUSY = "import time\nt = time.time() + {s}\nwhile time.time() < t:\n    pass\n"


def run_config(threads: int, policy: str | None, reps: int, budget: float,
               timeout: float) -> dict:
    """One configuration in a fresh interpreter; returns its timings (or an error)."""
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    env["OMP_NUM_THREADS"] = str(threads)
    if policy:
        env["OMP_WAIT_POLICY"] = policy
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        p = subprocess.run([sys.executable, "-c", _CHILD, str(threads), str(reps), str(budget),
                            here], capture_output=True, text=True, env=env, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"over {timeout:.0f} s"}
    if p.returncode != 0:
        return {"error": (p.stderr.strip().splitlines() or ["?"])[-1][:120]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def start_busy(n: int, max_s: float) -> list[subprocess.Popen]:
    """``n`` CPU-bound processes that end by themselves after ``max_s`` seconds."""
    return [subprocess.Popen([sys.executable, "-c", _BUSY.format(s=max_s)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for _ in range(n)]


def stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        p.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=15, help="timed forwards per configuration")
    ap.add_argument("--budget-s", type=float, default=15.0,
                    help="stop a configuration after this long (at least 3 forwards)")
    ap.add_argument("--busy", type=int, default=2, help="busy processes in the 'busy' rows")
    ap.add_argument("--busy-max-s", type=float, default=120.0,
                    help="each busy process ends by itself after this long")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--policies", nargs="+", default=["default", "PASSIVE"])
    ap.add_argument("--json", default=None, help="also write the rows here")
    args = ap.parse_args(argv)
    timeout = args.budget_s + 90.0
    rows = []
    print(f"# CP-RPN 480 x 480, shipped weights, inter-op threads 1; {os.cpu_count()} CPUs, "
          "shared machine: timings are noisy")
    print(f"{'load':>7} {'threads':>7} {'OMP_WAIT_POLICY':>15} {'n':>3} {'median ms':>10} "
          f"{'p90 ms':>8}")
    for load in ("quiet", "busy"):
        for threads in args.threads:
            for policy in args.policies:
                busy = start_busy(args.busy, args.busy_max_s) if load == "busy" else []
                try:
                    time.sleep(0.5 if busy else 0.0)  # let the busy loops get going
                    r = run_config(threads, None if policy == "default" else policy,
                                   args.reps, args.budget_s, timeout)
                finally:
                    stop(busy)
                r.update(load=load, threads=threads, policy=policy)
                rows.append(r)
                if "error" in r:
                    print(f"{load:>7} {threads:>7} {policy:>15} error: {r['error']}")
                else:
                    print(f"{load:>7} {threads:>7} {policy:>15} {r['n']:>3} "
                          f"{r['median'] * 1e3:10.1f} {r['p90'] * 1e3:8.1f}", flush=True)
    if args.json:
        from cprpn.fsutil import atomic_write_json  # imported late: importing cprpn sets OMP_WAIT_POLICY

        atomic_write_json(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
